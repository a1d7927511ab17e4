"""Exceptions shared by the SUMO-facing modules of levelk_sumo."""

from __future__ import annotations


class ScenarioError(ValueError):
    """A scenario file (sumocfg, net, routes) is missing, broken or rejected by SUMO.

    The message names the file and says how to rebuild it (``make net``).
    """


class SumoNotFoundError(RuntimeError):
    """A SUMO binary (sumo, sumo-gui, netconvert) or library cannot be found.

    The message names the binary and how to install it
    (``pip install eclipse-sumo==1.28.0`` / ``make install``).
    """


class ConfigError(ValueError):
    """A configuration value or key is invalid (raised by :mod:`levelk_sumo.config`)."""


class PolicyError(ValueError):
    """A missing, corrupt or mismatched policy (unknown level, wrong task, bad file)."""


class RecordingError(ValueError):
    """A missing, corrupt or incomplete episode recording (the message names the file)."""


def require_observation_size(what: str, takes: object, gives: int) -> None:
    """Raise a :class:`PolicyError` naming ``what`` (a policy or agent) if it takes observations of another
    size ``takes`` (floats; a space's shape tuple is shown as its size if flat) than the env's config gives
    (``gives`` floats)."""
    if isinstance(takes, tuple) and len(takes) == 1:
        takes = takes[0]
    if takes != gives:
        raise PolicyError(
            f"{what} takes observations of size {takes}, the env's config gives {gives}: it was "
            "trained with other `observation` settings than this config's"
        )
