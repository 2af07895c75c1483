"""Reading problem files, and writing results as they come (JSON, CSV, exports)."""
