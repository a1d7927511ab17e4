"""The shielded levels' collisions by circumstance (levelk_sumo/evaluation/shield_causes.py): each
circumstance is told apart on hand-made facts, a body turned across its lane line reaches over it, and on a
recorded episode the ego the shield stopped across its lane line is found there, hit by a level-0 car of the
other lane; each shielded ending is counted beside another variant's outcome on the same episode; the
``safety-causes --shield-store`` command reports a shielded level (with ``--beside-unmasked``, beside the unmasked
level's episodes) and refuses what it cannot."""

import dataclasses
import json
import shutil
from collections import Counter
from types import SimpleNamespace

import numpy as np
import pytest

from levelk_sumo.config import EnvConfig
from levelk_sumo.evaluation.shield_causes import (
    CIRCUMSTANCES,
    TIMEOUT_ENDINGS,
    TIMEOUT_PLACES,
    circumstance_of,
    endings_beside,
    lane_borders,
    moving_actions,
    reach_into_next_lane,
    summarise_circumstances,
    timeout_ending,
    timeout_place,
)
from levelk_sumo.reporting.tables import shield_causes_table

LENGTH, WIDTH = 4.0, 1.8  # m, the default car


def facts(fault="other_at_fault", verified=True, ego_speed=0.0, across=True, time=10.0, **extra):
    return {
        "fault": fault,
        "verified": verified,
        "ego_speed": ego_speed,
        "across_lane_line": across,
        "time": time,
        **extra,
    }


def test_each_circumstance_is_told_apart_in_its_order():
    assert circumstance_of(facts(fault="unavoidable_at_spawn", verified=False)) == "unavoidable_at_spawn"
    assert circumstance_of(facts(fault="ego_at_fault", verified=False)) == "ego_at_fault"
    assert circumstance_of(facts(verified=False)) == "before_a_verified_start"
    assert circumstance_of(facts()) == "standing_across_its_lane_line"
    assert circumstance_of(facts(fault="struck", across=False)) == "standing_in_its_lane"
    assert circumstance_of(facts(ego_speed=0.19, across=False)) == "standing_in_its_lane"  # below 0.2 m/s
    assert circumstance_of(facts(ego_speed=0.2)) == "moving"


def test_a_body_turned_across_its_lane_line_reaches_into_the_next_lane_and_never_off_the_road():
    road = SimpleNamespace(
        lane_centres_y=(0.0, 3.0), lane_width=3.0
    )  # lane 0 from -1.5 m to 1.5 m, lane 1 to 4.5 m
    low, high = lane_borders(road)
    assert low.tolist() == [-1.5, 1.5] and high.tolist() == [1.5, 4.5]
    assert reach_into_next_lane(0.0, 0.0, 0.0, 0, LENGTH, WIDTH, low, high) == (-1, 0.0)  # on its centre line
    assert reach_into_next_lane(0.0, 0.6, 0.0, 0, LENGTH, WIDTH, low, high) == (
        -1,
        0.0,
    )  # its side on the line
    # a merge given up at 0.467 rad: the nose reaches over the line by L/2 sin + W/2 cos - (1.5 - y)
    into, depth = reach_into_next_lane(0.0, 1.49, 0.467, 0, LENGTH, WIDTH, low, high)
    assert into == 1 and depth == pytest.approx(2.0 * np.sin(0.467) + 0.9 * np.cos(0.467) - 0.01)
    into, depth = reach_into_next_lane(0.0, 2.2, -0.3, 1, LENGTH, WIDTH, low, high)  # down from lane 1
    assert into == 0 and depth == pytest.approx(1.5 - (2.2 - 2.0 * np.sin(0.3) - 0.9 * np.cos(0.3)))
    assert reach_into_next_lane(0.0, -0.7, -0.3, 0, LENGTH, WIDTH, low, high) == (
        -1,
        0.0,
    )  # over the road's edge


def test_a_time_out_is_placed_at_the_blocked_car_within_two_car_lengths_of_it():
    assert timeout_place(0, 0, 2 * LENGTH, LENGTH) == "at_the_blocked_car"  # the bound counts as "at"
    assert timeout_place(0, 0, 0.5, LENGTH) == "at_the_blocked_car"
    assert timeout_place(0, 0, 2 * LENGTH + 0.01, LENGTH) == "behind_in_the_merging_lane"
    assert (
        timeout_place(1, 0, 0.5, LENGTH) == "in_another_lane"
    )  # wherever it stands, outside the merging lane


MOVES = moving_actions(EnvConfig())  # desired speeds 0, 3, 5 m/s; stay, then change lanes
EVERY = np.ones(6, dtype=bool)
STOPS_ONLY = ~MOVES  # only the stops verified
STAND_IN = np.arange(6) == 0  # nothing verified: action 0 stands in


def test_a_time_out_ends_by_what_the_policy_asked_for_and_the_shield_let_through():
    assert MOVES.tolist() == [False, True, True, False, True, True]
    # a move asked for and not executed: the shield refused it, whatever else happened
    assert timeout_ending([0, 4, 0], [EVERY, STOPS_ONLY, EVERY], [True, False, True], MOVES) == (
        "shield_refused_a_move"
    )
    # stops only, a move verified in every decision: the policy waited where it could have gone
    assert timeout_ending([0, 3, 0], [EVERY, MOVES | STAND_IN, EVERY], [True] * 3, MOVES) == (
        "stopped_with_moves_verified"
    )
    # stops only, one decision without a verified move (the stand-in or stops alone)
    assert timeout_ending([0, 0, 3], [EVERY, STAND_IN, EVERY], [True, False, True], MOVES) == (
        "stopped_moves_refused"
    )
    assert timeout_ending([0, 0], [STOPS_ONLY, STOPS_ONLY], [True, True], MOVES) == "stopped_moves_refused"
    # a replaced stop is no refused move: moves asked for were all executed
    assert timeout_ending([1, 0, 5], [EVERY, STAND_IN, EVERY], [True, False, True], MOVES) == "moved_as_asked"


def timeout(place, gap, decisions=80, replaced=0, unverified=0, ending="stopped_with_moves_verified"):
    return {
        "place": place,
        "gap_to_blocked_m": gap,
        "ego_speed": 0.0,
        "decisions": decisions,
        "replaced": replaced,
        "no_verified_action": unverified,
        "ending": ending,
    }


def test_the_summary_counts_the_time_outs_by_place_and_the_decisions_the_shield_stepped_in():
    episodes = [
        {"seed": 7, "outcome": "timeout", "timeout": timeout("at_the_blocked_car", 2.0, 80, 20, 10)},
        {"seed": 5, "outcome": "timeout", "timeout": timeout("at_the_blocked_car", 4.0, 80, 40, 30)},
        {"seed": 6, "outcome": "timeout", "timeout": timeout("behind_in_the_merging_lane", 30.0, 40, 0, 0)},
        {"seed": 9, "outcome": "timeout", "timeout": timeout("in_another_lane", -50.0, 80, 0, 0, "moved_as_asked")},
        {"seed": 8, "outcome": "success"},
    ]  # fmt: skip
    summary = summarise_circumstances(episodes)
    assert list(summary["timeouts_by_ending"]) == list(TIMEOUT_ENDINGS)
    assert summary["timeouts_by_ending"]["stopped_with_moves_verified"]["count"] == 3
    assert summary["timeouts_by_ending"]["moved_as_asked"]["rate"] == pytest.approx(0.2)  # of all episodes
    assert summary["timeouts"] == 4 and summary["collisions"] == 0
    assert list(summary["timeouts_by_place"]) == list(TIMEOUT_PLACES)
    assert summary["timeouts_by_place"]["at_the_blocked_car"]["count"] == 2
    assert summary["timeouts_by_place"]["at_the_blocked_car"]["rate"] == pytest.approx(0.4)
    assert summary["timeouts_by_place"]["in_another_lane"]["count"] == 1
    assert summary["timeout_decisions_replaced"] == pytest.approx(60 / 280)  # over the time-outs' decisions
    assert summary["timeout_decisions_no_verified_action"] == pytest.approx(40 / 280)
    # the gap's quartiles: of the merging-lane time-outs only (another lane has no blocked car ahead)
    assert summary["timeout_gap_to_blocked_m_quartiles"] == [3.0, 4.0, 17.0]
    assert [t["seed"] for t in summary["timeout_episodes"]] == [5, 6, 7, 9]


def test_the_summary_counts_every_circumstance_over_all_episodes():
    across = facts(partner_driver="level 0", partner_in_lane_reached_into=True, partner_cooperation=0.1)
    across_learned = facts(
        partner_driver="level 2", partner_in_lane_reached_into=True, partner_cooperation=None
    )
    episodes = [
        {"seed": 3, "outcome": "collision", "collision": across | {"circumstance": circumstance_of(across)}},
        {"seed": 1, "outcome": "collision", "collision": across_learned | {"circumstance": "standing_across_its_lane_line"}},
        {"seed": 2, "outcome": "collision", "collision": facts(verified=False) | {"circumstance": "before_a_verified_start"}},
        {"seed": 4, "outcome": "success"},
        {"seed": 5, "outcome": "timeout"},
    ]  # fmt: skip
    summary = summarise_circumstances(episodes)
    assert summary["episodes"] == 5 and summary["collisions"] == 3
    assert list(summary["by_circumstance"]) == list(CIRCUMSTANCES)
    assert summary["by_circumstance"]["standing_across_its_lane_line"]["count"] == 2
    assert summary["by_circumstance"]["standing_across_its_lane_line"]["rate"] == pytest.approx(0.4)
    assert summary["by_circumstance"]["moving"]["count"] == 0
    assert (
        summary["across_hit_by_level0_of_the_lane_reached_into"] == 1
    )  # the learned partner is not a level-0 car
    assert summary["across_partner_mean_cooperation"] == pytest.approx(0.1)
    assert [e["seed"] for e in summary["collision_episodes"]] == [1, 2, 3]


def test_each_shielded_ending_is_counted_by_the_other_variants_outcome_on_the_same_episode():
    collided = facts() | {"circumstance": "standing_across_its_lane_line"}
    episodes = [
        {"seed": 1, "outcome": "timeout", "timeout": timeout("at_the_blocked_car", 2.0)},
        {"seed": 2, "outcome": "timeout", "timeout": timeout("at_the_blocked_car", 2.0, ending="moved_as_asked")},
        {"seed": 3, "outcome": "collision", "collision": collided},
        {"seed": 4, "outcome": "success"},
        {"seed": 5, "outcome": "success"},
    ]  # fmt: skip
    entry = summarise_circumstances(episodes)
    unmasked = [
        {"seed": 1, "outcome": "success"},
        {"seed": 2, "outcome": "timeout"},
        {"seed": 3, "outcome": "success"},
        {"seed": 4, "outcome": "collision"},
        {"seed": 5, "outcome": "success"},
    ]
    beside = endings_beside(entry, unmasked, range(1, 6))
    by_ending = beside["by_ending"]
    assert by_ending["timeout:stopped_with_moves_verified"] == {"success": 1, "timeout": 0, "collision": 0}
    assert by_ending["timeout:moved_as_asked"] == {"success": 0, "timeout": 1, "collision": 0}
    assert by_ending["collision:standing_across_its_lane_line"]["success"] == 1
    assert by_ending["success"] == {"success": 1, "timeout": 0, "collision": 1}
    assert sum(sum(c.values()) for c in by_ending.values()) == beside["episodes"] == 5
    # lost: the unmasked succeeded and the shielded did not (1, 3); gained: the reverse (4)
    assert (beside["lost"], beside["gained"]) == (2, 1)
    table = shield_causes_table({"by_level": {"3": entry | {"beside_unmasked": beside}}})
    assert "| 3 | succeeded | 2 | 1 | 0 | 1 |" in table
    assert "|  | collided: standing, across its lane line | 1 | 1 | 0 | 0 |" in table
    assert "collided: moving" not in table  # an ending of no episode: no row
    assert "-1 of 5 episodes (-20.0 points of success)" in table
    for other in (
        unmasked[:4],  # a shielded failure's episode missing
        [*unmasked[:3], unmasked[4]],  # a shielded success's episode missing
        [*unmasked[1:], {"seed": 9, "outcome": "success"}],  # another episode instead
        [*unmasked, unmasked[0]],  # an episode twice
    ):
        with pytest.raises(ValueError, match="not the shielded level's 5"):
            endings_beside(entry, other, range(1, 6))
    with pytest.raises(ValueError, match="episodes of other seeds"):
        endings_beside(entry, [{"seed": s, "outcome": "success"} for s in range(2, 7)], range(2, 7))


def test_a_shielded_report_is_published_by_circumstance_and_a_masked_one_by_cause(tmp_path):
    from levelk_sumo.cli.safety_command import causes_section

    across = facts(partner_driver="level 0", partner_in_lane_reached_into=True, partner_cooperation=0.2)
    episodes = [
        {"seed": 0, "outcome": "collision", "collision": across | {"circumstance": circumstance_of(across)}},
        {"seed": 1, "outcome": "success"},
        {"seed": 2, "outcome": "timeout", "timeout": timeout("at_the_blocked_car", 3.0, 80, 8, 4)},
    ]
    report = {
        "episodes": 3,
        "first_seed": 2000000,
        "store": "experiments/shield/policies/seed0",
        "n_cars": [50, 50],
        "overrides": [],
        "config_file": None,
        "readme_section": "safety_causes_shield",
        "shield_store": "experiments/shield/policies",
        "command": "python -m levelk_sumo.cli safety-causes --shield-store experiments/shield/policies",
        "by_level": {"1": summarise_circumstances(episodes)},
    }
    text = causes_section(report, tmp_path / "causes.json")  # what `publish` rewrites from the file
    assert "| 1 | unavoidable at spawn | 0 |" in text and "|  | standing, across its lane line | 1 |" in text
    assert "shielded: `experiments/shield/policies/seed0`" in text and "masked:" not in text
    assert "(their mean cooperation c 0.20)" in text
    assert "| 1 | in the merging lane, within 2 car lengths of the blocked car | 1 | 33.3 % (" in text
    assert "took over with its fail-safe plan) in 10.0 %, and verified no action at all in 5.0 %" in text
    assert "in the merging lane: median 3.0 m" in text
    assert "|  | the policy asked to stop, with a move verified in every decision | 1 | 33.3 % (" in text
    # a report of the first version (no time-outs in it) publishes its collisions alone
    old = {k: v for k, v in report["by_level"]["1"].items() if not k.startswith("timeout")}
    text = causes_section(report | {"by_level": {"1": old}}, tmp_path / "causes.json")
    assert "standing, across its lane line" in text and "where the time-out ended" not in text
    # one of the second version (time-outs by place, not by how they ended): no endings table
    second = {k: v for k, v in report["by_level"]["1"].items() if k != "timeouts_by_ending"}
    text = causes_section(report | {"by_level": {"1": second}}, tmp_path / "causes.json")
    assert "where the time-out ended" in text and "last 10 decisions" not in text
    # a level without time-outs says so, under the same table
    none = summarise_circumstances(episodes[:2])
    text = causes_section(report | {"by_level": {"1": none}}, tmp_path / "causes.json")
    assert "| 1 | in the merging lane, within 2 car lengths of the blocked car | 0 |" in text
    assert "- Level 1: no time-out in 2 episodes." in text


def shielded_copy_of_the_shipped_level_1(root):
    """A store whose level 1 is the shipped one, its metadata saying it was trained with the shield (so the
    command takes it; the ego is then shielded as a shielded level's is)."""
    folder = root / "seed0" / "level1"
    shutil.copytree("experiments/curriculum/policies/seed0/level1", folder)
    meta = json.loads((folder / "metadata.json").read_text())
    meta["config"]["env"].setdefault("safety", {})["mode"] = "shield"
    (folder / "metadata.json").write_text(json.dumps(meta))
    return root


@pytest.mark.sumo
def test_a_recorded_episode_finds_the_ego_the_shield_stopped_across_its_lane_line():
    from levelk_sumo.agents.store import seed_store
    from levelk_sumo.evaluation.episodes import evaluation_env_config, run_episode
    from levelk_sumo.evaluation.fanout import EpisodeWorker, build_spec
    from levelk_sumo.evaluation.shield_causes import collision_circumstances

    config = evaluation_env_config(1, None, EnvConfig())
    config = dataclasses.replace(config, safety=dataclasses.replace(config.safety, mode="shield"))
    spec = build_spec(1, "shielded", config, seed_store("experiments/curriculum/policies", 0), 7, 1)
    env, controller = EpisodeWorker().env_and_controller(spec)
    # episode 7 of the shipped level 1, shielded: it gives up a merge and stands across its lane line
    episode = collision_circumstances(env, controller, 7)
    found = episode["collision"]
    assert found["circumstance"] == "standing_across_its_lane_line" and found["fault"] == "other_at_fault"
    assert found["verified"] and found["ego_speed"] < 0.2 and found["reach_into_next_lane_m"] > 0.5
    assert found["partner_driver"] == "level 0" and found["partner_in_lane_reached_into"]
    assert found["partner_cooperation"] < 0.5  # a car that seldom yields to a car reaching into its lane
    played = run_episode(env, controller, 7)  # the same episode as every evaluation plays it
    assert (played.outcome, played.collision_fault, played.time) == (
        "collision",
        found["fault"],
        found["time"],
    )


@pytest.mark.sumo
def test_the_command_reports_the_shielded_level_and_reads_its_episodes_back(tmp_path, capsys):
    from levelk_sumo.cli.app import main

    store = shielded_copy_of_the_shipped_level_1(tmp_path / "shield")
    out = tmp_path / "causes.json"
    # episode 27 in the level's own population (50 cars): hit before any fail-safe manoeuvre passed
    args = [
        "safety-causes",
        "--shield-store",
        str(store),
        "--levels",
        "1",
        "--episodes",
        "1",
        "--workers",
        "1",
    ]
    assert main([*args, "--seed", "27", "--out", str(out)]) == 0
    report = json.loads(out.read_text())
    level = report["by_level"]["1"]
    assert report["shield_store"] == str(store) and report["readme_section"] == "safety_causes_shield"
    assert level["collisions"] == 1 and level["by_circumstance"]["before_a_verified_start"]["count"] == 1
    (episode,) = level["collision_episodes"]
    assert episode["seed"] == 27 and not episode["verified"] and episode["fault"] == "other_at_fault"
    assert "|  | before a verified start | 1 | 100.0 % (" in capsys.readouterr().out
    assert main([*args, "--seed", "27", "--out", str(out)]) == 0  # the same episodes: read back, not played
    assert "level 1: read back from" in capsys.readouterr().out
    assert main([*args, "--seed", "28", "--out", str(out)]) == 0  # other episodes: played
    assert "read back" not in capsys.readouterr().out
    assert json.loads(out.read_text())["first_seed"] == 28
    # episode 14: a time-out, the ego standing in the merging lane 1.5 m behind the blocked car
    assert main([*args, "--seed", "14", "--out", str(out)]) == 0
    level = json.loads(out.read_text())["by_level"]["1"]
    assert level["timeouts"] == 1 and level["timeouts_by_place"]["at_the_blocked_car"]["count"] == 1
    (stuck,) = level["timeout_episodes"]
    assert (
        stuck["seed"] == 14 and stuck["gap_to_blocked_m"] == pytest.approx(1.5) and stuck["decisions"] == 80
    )
    assert stuck["ending"] in TIMEOUT_ENDINGS and level["timeouts_by_ending"][stuck["ending"]]["count"] == 1


def test_the_command_counts_the_shielded_endings_beside_the_unmasked_levels_outcomes(tmp_path, capsys):
    from levelk_sumo.cli.app import main

    store = shielded_copy_of_the_shipped_level_1(tmp_path / "shield")
    own = tmp_path / "own"
    episodes = ["--levels", "1", "--episodes", "2", "--seed", "14", "--workers", "1"]
    assert main(["safety-own", "--shield-store", str(store), *episodes, "--out", str(own)]) == 0
    out = tmp_path / "causes.json"
    causes = ["safety-causes", "--shield-store", str(store), *episodes, "--out", str(out)]
    assert main([*causes, "--beside-unmasked", str(own)]) == 0
    report = json.loads(out.read_text())
    beside = report["by_level"]["1"]["beside_unmasked"]
    assert report["beside_unmasked"] == str(own) and beside["episodes"] == 2
    # episode by episode, the pairs of outcomes safety-own's two cells hold (the shielded ending's kind
    # is the shielded cell's outcome)
    cells = {
        v: {r["seed"]: r["outcome"] for r in json.loads(next((own / "cells").glob(f"level1_{v}_*")).read_text())["results"]}
        for v in ("shielded", "unmasked")
    }  # fmt: skip
    pairs = Counter((cells["shielded"][s], cells["unmasked"][s]) for s in (14, 15))
    counted = Counter()
    for ending, by_outcome in beside["by_ending"].items():
        for outcome, n in by_outcome.items():
            counted[(ending.partition(":")[0], outcome)] += n
    assert +counted == pairs
    assert "| the unmasked level on it: succeeded |" in capsys.readouterr().out
    other_store = shielded_copy_of_the_shipped_level_1(tmp_path / "shield2")
    no_stores = tmp_path / "no_stores"
    no_stores.mkdir()
    record = json.loads((own / "own_population.json").read_text())
    del record["stores"]["shielded"]
    (no_stores / "own_population.json").write_text(json.dumps(record))
    refusals = [
        ([*causes, "--seed", "15"], own, "its episodes are 2 from seed 14"),
        ([*causes, "--set", "scene.n_cars=[40,40]"], own, "no cell of the unmasked level 1"),
        (["safety-causes", "--shield-store", str(other_store), *episodes], own, "its shielded levels are"),
        (causes, no_stores, "names no unmasked and shielded stores"),
        (causes, tmp_path / "nothing", "no readable own_population.json"),
    ]
    # other episodes, settings or shielded levels than the folder's: named before any episode is played
    for args, folder, message in refusals:
        assert main([*args, "--beside-unmasked", str(folder), "--out", str(tmp_path / "y.json")]) != 0
        assert message in capsys.readouterr().err and not (tmp_path / "y.json").exists()


def test_the_shielded_command_refuses_what_it_cannot_explain(tmp_path, capsys):
    from levelk_sumo.cli.app import main

    refusals = [
        (["--shield-store", "experiments/curriculum/policies", "--levels", "1"], "not trained with the fail-safe shield"),
        (["--shield-store", str(tmp_path), "--levels", "3"], "holds no trained level 3"),
        (["--shield-store", str(tmp_path), "--levels", "2"], "not merging levels"),
        (["--shield-store", str(tmp_path)], "holds no shielded merging level"),
        (["--shield-store", "experiments/curriculum/policies", "--update-readme"], "--readme-section"),
        (["--shield-store", str(tmp_path), "--set", "safety.shield_penalty=0.1"], "a --set of them is not applied"),
        (["--beside-unmasked", str(tmp_path)], "it needs --shield-store"),
    ]  # fmt: skip
    for args, message in refusals:
        out = tmp_path / "x.json"
        assert main(["safety-causes", "--episodes", "1", "--workers", "1", "--out", str(out), *args]) != 0
        assert message in capsys.readouterr().err
    assert not (tmp_path / "x.json").exists()
