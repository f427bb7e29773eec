"""Fleet analysis: ``analyze`` over thousands of sessions as Dask tasks, two tables, a report.

Theory of operation. The client finds the session files (``sessions``: files, directories,
globs; the crane from ``--crane-from``, a ``crane.txt`` sidecar or the directory), hashes
each, and submits one task per session whose row is missing or was computed from other
bytes, another parameter file or another gateway version (``run``). A task (``task``)
runs exactly ``analyze``'s core and returns only a row and the session's events, never
the per-decision series. Rows are kept as they arrive, in part files merged into
``sessions.parquet`` and ``events.parquet`` at the end (``tables``), so an interrupted
run loses nothing it finished and a second run computes nothing. ``report`` then writes
a self-contained ``report.html`` over the whole table, with ``analyze --plot`` figures of
the worst sessions made as tasks too. ``cluster`` starts a LocalCluster on 127.0.0.1 or
connects to an existing scheduler. docs/fleet.md is the user's page.
"""
