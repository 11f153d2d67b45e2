"""What a run leaves on disk and what it ran under, for the sweep and for ``TuneResult``.

- :mod:`~amppi.records.rows`: ``results.csv``'s columns (one row per evaluation), the
  per-cell files and their validation (:class:`~amppi.records.rows.ResultsError`).
- :mod:`~amppi.records.manifest`: ``manifest.json``, the settings, versions, devices,
  code revision and timings.
- :mod:`~amppi.records.provenance`: settings records as JSON, their differences, and
  the fingerprint of the amppi sources.
- :mod:`~amppi.records.host`: the devices, host, libraries and checkout.
- :mod:`~amppi.records.atomic`: files written whole or not at all.
- :mod:`~amppi.records.lock`: one writer per run folder (an OS file lock).
"""
