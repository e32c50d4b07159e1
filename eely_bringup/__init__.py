"""Eely bring-up: the ``eely`` command line (scenarios, launcher and runner follow)."""
