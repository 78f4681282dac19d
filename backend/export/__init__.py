"""Session exports: CSV, Parquet, C3D, JSON metadata, PDF report and a zip of all, each streamed."""
