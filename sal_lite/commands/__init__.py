"""Thin command modules for :mod:`sal_lite.cli`: argument parsing only, then one library call.

Each defines ``add_arguments(parser)`` and ``run(args) -> int``.
"""
