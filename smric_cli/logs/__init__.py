"""Run logs: one Parquet row per controller tick, with the resolved config in the file metadata."""
