"""The companion process: the asyncio edge around the pure flight session."""
