"""The MCAP flight log: channel schemas, the writer, the per-tick recorder, merging logs."""
