"""``csa report``: study measures (Eq. 8-9, total time, quality, NASA-TLX) from run logs.

``read_run`` reads a run directory's ``log.mcap``; ``make_report`` writes the tables and
figures; ``report_cmd`` (in ``cli``) is the click command.
"""
