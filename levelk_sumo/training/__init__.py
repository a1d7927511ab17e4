"""Training the curriculum: one level (``train_level``), resumable from checkpoints."""

# Shipped model.zip files pickled the schedule as ``levelk_sumo.training.LinearSchedule``
# (its module before the package was layered); this name keeps them loading.
from levelk_sumo.agents.schedules import LinearSchedule

__all__ = ["LinearSchedule"]
