"""SUMO's side of ``traffic: sumo`` (docs/traffic.md): the per-car vehicle types and lane-change modes.

No SUMO call here (those are all in :mod:`levelk_sumo.sumo.bridge`): this module turns each
level-0 car's Table I draw into the attributes of its own SUMO vehicle type, from the
``sumo_car`` template of the scenario's route file.

The mapping (docs/traffic.md, "Table I in SUMO"):

* IDM: ``accel`` = a_max, ``decel`` = d_cmf, ``tau`` = T, ``minGap`` = s_min, ``delta`` = delta,
  ``maxSpeed`` = v_des (with ``speedFactor`` 1, SUMO's desired speed), ``emergencyDecel`` =
  ``env.vehicle.max_brake`` (the clip of every IDM output);
* cooperation c: ``lcCooperative`` (willingness to change lanes to help others) and
  ``lcCooperativeSpeed`` (willingness to adapt the speed to let a blocked car in, SUMO's
  counterpart of yielding) both = c;
* lane roles (``env.mobil.lanes_keep_roles``): top-lane cars and merging cars once they reached the
  top lane keep their lane (:data:`KEEP_LANE`); merging cars in the blocked lane may change
  (:data:`FREE`, SUMO's default mode).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from levelk_sumo.errors import ScenarioError

#: The vType of the routes file that every SUMO-driven car's own type starts from.
TEMPLATE_TYPE = "sumo_car"
#: laneChangeMode of a car that may change lanes: SUMO's default (strategic, cooperative,
#: speed-gain and keep-right changes if not overridden by TraCI, sublane manoeuvres).
FREE = 1621
#: laneChangeMode of a car that keeps its lane: only sublane manoeuvres (keeping SL2015's lateral
#: alignment, the lane centre) and respecting others, no lane change of its own.
KEEP_LANE = 1536
#: Attributes a car's draw replaces (the template's values of them are never used).
PER_CAR = (
    "accel",
    "decel",
    "tau",
    "minGap",
    "delta",
    "maxSpeed",
    "emergencyDecel",
    "lcCooperative",
    "lcCooperativeSpeed",
)


def template_attributes(routes_file: str | Path, type_id: str = TEMPLATE_TYPE) -> dict[str, str]:
    """Attributes (without ``id``) of vType ``type_id`` in a SUMO routes file; ScenarioError if absent."""
    path = Path(routes_file)
    try:
        root = ET.parse(path).getroot()
    except (ET.ParseError, OSError) as exc:
        raise ScenarioError(f"cannot read the vehicle types of {path} ({exc})") from None
    for vtype in root.iter("vType"):
        if vtype.get("id") == type_id:
            return {k: v for k, v in vtype.attrib.items() if k != "id"}
    raise ScenarioError(f"{path} has no vType '{type_id}', which traffic: sumo needs (see docs/traffic.md)")


def type_id_of(vehicle_id: str) -> str:
    """The id of a SUMO-driven car's own vehicle type."""
    return f"{vehicle_id}.type"


def car_vtypes(
    vehicle_ids, idm, cooperation: np.ndarray, max_brake: float, template: dict[str, str]
) -> list[tuple[str, dict[str, str]]]:
    """(type id, attributes) of each SUMO-driven car: the template with the car's own draw.

    ``idm``: the cars' :class:`~levelk_sumo.sim.drivers.IdmArrays` rows (SI units), ``cooperation``
    their c. Numbers are written with ``repr`` so SUMO reads back the very doubles drawn.
    """
    out = []
    for k, vid in enumerate(vehicle_ids):
        attributes = dict(template)
        attributes.update(
            {
                "accel": repr(float(idm.a_max[k])),
                "decel": repr(float(idm.d_cmf[k])),
                "tau": repr(float(idm.time_headway[k])),
                "minGap": repr(float(idm.s_min[k])),
                "delta": repr(float(idm.delta[k])),
                "maxSpeed": repr(float(idm.v_des[k])),
                "emergencyDecel": repr(float(max_brake)),
                "lcCooperative": repr(float(cooperation[k])),
                "lcCooperativeSpeed": repr(float(cooperation[k])),
            }
        )
        out.append((type_id_of(vid), attributes))
    return out


def lane_change_modes(
    merging_role: np.ndarray, lanes: np.ndarray, merging_lane: int, keep_roles: bool
) -> np.ndarray:
    """laneChangeMode of each car: with lane roles only merging cars still in the blocked lane are free."""
    if not keep_roles:
        return np.full(len(lanes), FREE, dtype=np.int64)
    free = np.asarray(merging_role, dtype=bool) & (np.asarray(lanes) == merging_lane)
    return np.where(free, FREE, KEEP_LANE).astype(np.int64)
