"""Moved to :mod:`amppi.records.rows` (with :mod:`amppi.records.atomic` and
:mod:`amppi.records.manifest`); this name stays for scripts that import it."""

from amppi.records.atomic import *  # noqa: F403
from amppi.records.atomic import TEMP_PREFIX, remove_stale_temporaries  # noqa: F401
from amppi.records.manifest import *  # noqa: F403
from amppi.records.rows import *  # noqa: F403
from amppi.records.rows import LEGACY_COLUMNS, read_rows  # noqa: F401
