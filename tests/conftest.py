"""Shared fixtures: the real PostgreSQL and Redis servers of :mod:`tests.servers`."""

pytest_plugins = ["tests.servers"]
