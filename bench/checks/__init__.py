"""Checks: pass/fail runs on a device the test suite does not reach (a GPU machine)."""
