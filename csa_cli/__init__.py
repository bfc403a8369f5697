"""csa: corrective shared autonomy (Hagenow et al., RA-L 2021) as a toolkit."""

__version__ = "0.1.0"
