"""Helpers shared by several test modules: ``from tests.helpers.worlds import small_world``."""
