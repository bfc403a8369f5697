"""Run logs: the per-tick contract (``schema``), ``RunLogger`` (``logger``), the MCAP
and Rerun writers (``mcap_write``, ``rrd``), the MCAP reader and checker (``mcap_read``).

Importing this package imports no logging backend; each backend loads in its module.
"""
