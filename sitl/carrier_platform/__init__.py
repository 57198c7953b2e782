"""The carrier-platform vehicle (dissertation chapter 4, docs/carrier-platform.md) flown
in-process: its scenarios, the one-kernel flight loop, its MCAP log."""
