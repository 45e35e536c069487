"""pipeloc: localization of robots in pipe networks (Worley and Anderson, ECMR 2021)."""

__version__ = "0.1.0"
