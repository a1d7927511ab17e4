"""The command line (``levelk-sumo``, ``python -m levelk_sumo.cli``): the top layer; nothing imports it."""

from levelk_sumo.cli.app import main

__all__ = ["main"]
