"""Recording missions to MCAP and replaying them: logs as regression tests."""
