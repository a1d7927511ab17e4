"""Masked rows against the shipped environments (evaluate --policy-store) and the unavoidable-at-spawn
counts of an older matrix filled in from its early collisions alone."""

import json
import shutil

import pytest

from levelk_sumo.agents.store import PolicyStore
from levelk_sumo.errors import ConfigError
from levelk_sumo.evaluation.episodes import UNAVOIDABLE
from levelk_sumo.evaluation.fanout import LocalBackend
from levelk_sumo.evaluation.matrix import make_spec, run_matrix, standard_config
from levelk_sumo.evaluation.safety import fill_unavoidable


def masked_copy(tmp_path, level=1):
    """A store holding the shipped level as if it had been trained with the mask."""
    root = tmp_path / "policies_masked" / "seed0"
    shutil.copytree(PolicyStore().level_dir(level), root / f"level{level}")
    meta_file = root / f"level{level}" / "metadata.json"
    meta = json.loads(meta_file.read_text())
    meta["config"]["agent"]["safety"] = "mask"
    meta_file.write_text(json.dumps(meta))
    return PolicyStore(root)


def test_a_row_from_another_store_gets_its_own_key_and_the_shipped_keys_stay(tmp_path):
    masked = masked_copy(tmp_path)
    shipped = make_spec(1, 1, standard_config(), PolicyStore(), 10, 3_000_000)
    spec = make_spec(1, 1, standard_config(), PolicyStore(), 10, 3_000_000, policy_store=masked)
    assert shipped.ego_policy is None and spec.ego_policy is not None
    assert [lv for lv, _, _ in spec.policies] == [1]  # the environment's level-1 cars: the shipped level 1
    assert spec.key != shipped.key and spec.env_key != shipped.env_key
    assert make_spec(1, 1, standard_config(), PolicyStore(), 10, 3_000_000, policy_store=PolicyStore()).key == shipped.key


@pytest.mark.sumo
def test_masked_rows_play_the_same_environments_and_older_matrices_get_their_counts(tmp_path):
    masked = masked_copy(tmp_path)
    base = standard_config()
    first = 3_000_048  # the cell's episodes 4000048.. hold two collisions unavoidable at spawn (the shipped matrix's)
    plain = run_matrix(base, PolicyStore(), tmp_path / "plain", rows=[1], cols=[0], episodes=6, base_seed=first,
                       backend=LocalBackend(1), progress=False, say=lambda _: None)
    rows = run_matrix(base, PolicyStore(), tmp_path / "rows", rows=[1], cols=[0], episodes=6, base_seed=first,
                      backend=LocalBackend(1), progress=False, say=lambda _: None, policy_store=masked)
    assert rows["policy_store"] == str(masked.root) and UNAVOIDABLE in rows["cells"][0]
    assert rows["cells"][0]["first_seed"] == plain["cells"][0]["first_seed"]  # the same episodes ...
    assert rows["cells"][0]["key"] != plain["cells"][0]["key"]  # ... of another ego
    # a matrix from before the criterion: its cells lack the counts; they are filled in from its early collisions
    old = json.loads((tmp_path / "plain" / "matrix.json").read_text())
    for cell in old["cells"]:
        del cell[UNAVOIDABLE]
    filled = fill_unavoidable(old, tmp_path / "plain", PolicyStore(), [1], backend=LocalBackend(1), say=lambda _: None)
    assert filled["cells"][0][UNAVOIDABLE]["count"] == plain["cells"][0][UNAVOIDABLE]["count"] >= 1
    assert filled["cells"][0][UNAVOIDABLE]["filled_in"] and UNAVOIDABLE not in old["cells"][0]
    with pytest.raises(ConfigError, match="other policies or settings"):
        fill_unavoidable(old, tmp_path / "plain", PolicyStore(), [1], policy_store=masked, backend=LocalBackend(1))
