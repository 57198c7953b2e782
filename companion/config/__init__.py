"""Configuration files on disk -> validated objects: vehicle files, mission files, the TOML reader."""
