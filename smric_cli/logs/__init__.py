"""Run logs: one row per controller tick, units in the field metadata, the resolved config in the file metadata.

* :mod:`.schema`: the one schema of ``smric sim`` and ``smric run`` logs (columns, units, metadata block);
* :mod:`.journal`: the crash-safe writer of real-time runs (ring buffer, writer thread, Arrow IPC journal);
* :mod:`.files`: the atomic Parquet finalisation every log goes through, and reading journals;
* :mod:`.recover`: a crashed run's journal into a normal log (``smric recover``);
* :mod:`.parquet`: ``write_run``/``read_run``, the offline simulation's side.
"""
