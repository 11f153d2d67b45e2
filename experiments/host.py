"""Moved to :mod:`amppi.records.host`; this name stays for scripts that import it."""

import sys

from amppi.records import host

sys.modules[__name__] = host
