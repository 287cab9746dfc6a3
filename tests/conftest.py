"""Shared pytest set-up: fixtures come from plugin modules, one line each."""

pytest_plugins = ["pg.fixtures"]
