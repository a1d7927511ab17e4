"""The ``replay`` command: a recorded episode in sumo-gui, continued from a saved moment, or as a GIF."""

from __future__ import annotations

import argparse
import sys

from levelk_sumo.envs.recording import load_recording
from levelk_sumo.errors import ConfigError, PolicyError, RecordingError, ScenarioError, SumoNotFoundError
from levelk_sumo.evaluation.replay import continue_from, load_ego_policy, play

GIF_FPS, GIF_EVERY = 10.0, 1  # --gif defaults: every 0.1 s step at 10 frames per second (real time)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "recording", help="episode folder written by RecordEpisode (meta.json, episode.npz, moments/)"
    )
    p.add_argument(
        "--from-moment",
        type=int,
        default=None,
        metavar="K",
        help="continue the co-simulation from the moment saved after K decisions",
    )
    p.add_argument(
        "--policy",
        default=None,
        help="with --from-moment: the ego's policy (policy_store model.zip) instead of the recorded actions",
    )
    p.add_argument(
        "--store", default=None, help="policy store of learned background levels (default: policies/)"
    )
    p.add_argument("--headless", action="store_true", help="plain SUMO (libsumo) instead of sumo-gui")
    p.add_argument(
        "--delay",
        type=float,
        default=None,
        help="wall-clock s per 0.1 s step (default 0.1 in sumo-gui, 0 headless)",
    )
    p.add_argument("--step-by-step", action="store_true", help="wait for Enter after every 0.1 s step")
    p.add_argument("--first-step", type=int, default=0, help="first sim step (0.1 s) shown when playing")
    p.add_argument(
        "--last-step", type=int, default=None, help="last sim step shown when playing (default: the end)"
    )
    p.add_argument("--screenshot", default=None, metavar="PNG", help="save sumo-gui's view to this file")
    p.add_argument(
        "--screenshot-at",
        type=int,
        default=None,
        metavar="STEP",
        help="sim step of the screenshot (default: the last shown)",
    )
    p.add_argument(
        "--zoom",
        type=float,
        default=None,
        help="sumo-gui zoom [%%] (default: the scenario's view settings, 700)",
    )
    p.add_argument("--keep-open", action="store_true", help="keep sumo-gui open at the end until Enter")
    p.add_argument(
        "--gif",
        default=None,
        metavar="FILE",
        help="write steps --first-step..--last-step as an animated GIF instead (no SUMO, no display)",
    )
    p.add_argument(
        "--fps", type=float, default=None, help=f"with --gif: frames per second (default {GIF_FPS:g})"
    )
    p.add_argument(
        "--every",
        type=int,
        default=None,
        metavar="N",
        help=f"with --gif: one frame every N sim steps of 0.1 s (default {GIF_EVERY})",
    )


def _write_gif(ns: argparse.Namespace, rec) -> None:
    from levelk_sumo.reporting.animation import write_gif

    clash = [
        opt
        for opt, value in (
            ("--from-moment", ns.from_moment),
            ("--policy", ns.policy),
            ("--screenshot", ns.screenshot),
            ("--step-by-step", ns.step_by_step),
            ("--keep-open", ns.keep_open),
        )
        if value is not None and value is not False
    ]
    if clash:
        raise ConfigError(f"--gif draws the recorded frames without SUMO: drop {' '.join(clash)}")
    fps = GIF_FPS if ns.fps is None else ns.fps
    every = GIF_EVERY if ns.every is None else ns.every
    res = write_gif(rec, ns.gif, first=ns.first_step, last=ns.last_step, every=every, fps=fps)
    s = res.steps
    print(
        f"wrote {res.path}: {res.frames} frames (steps {s.start}..{s[-1]} every {s.step}) of {res.size[0]}x{res.size[1]} px "
        f"at {fps:g} fps, {res.bytes} bytes"
    )


def run(ns: argparse.Namespace) -> int:
    """Run the ``replay`` command; errors are printed (exit status 2)."""
    gui = not ns.headless
    delay = ns.delay if ns.delay is not None else (0.1 if gui and not ns.screenshot else 0.0)
    try:
        rec = load_recording(ns.recording)
        m = rec.meta
        print(
            f"{rec.path}: seed {m.get('seed')}, {m['n_cars']} cars, {m.get('n_decisions')} decisions, "
            f"outcome {m['outcome']}; moments at decision steps {[e['step'] for e in m['moments']]}"
        )
        if ns.gif is not None:
            _write_gif(ns, rec)
            return 0
        if ns.fps is not None or ns.every is not None:
            raise ConfigError("--fps and --every set the frames of --gif FILE")
        if ns.from_moment is None:
            if ns.policy:
                raise ConfigError("--policy needs --from-moment K (playing shows the recorded episode)")
            res = play(
                rec,
                gui=gui,
                delay=delay,
                step_by_step=ns.step_by_step,
                first=ns.first_step,
                last=ns.last_step,
                screenshot=ns.screenshot,
                screenshot_at=ns.screenshot_at,
                keep_open=ns.keep_open,
                zoom=ns.zoom,
            )
            print(
                f"played {res['frames']} steps; SUMO poses within {res['max_pose_error']:.2e} m of the recording"
            )
        else:
            policy = load_ego_policy(ns.policy) if ns.policy else None
            res = continue_from(
                rec,
                ns.from_moment,
                gui=gui,
                ego_policy=policy,
                store=ns.store,
                delay=delay,
                step_by_step=ns.step_by_step,
                screenshot=ns.screenshot,
                screenshot_at=ns.screenshot_at,
                keep_open=ns.keep_open,
                zoom=ns.zoom,
            )
            line = f"continued {res['decisions']} decisions from step {ns.from_moment}: outcome {res['outcome']} (recorded {res['recorded_outcome']})"
            if "max_pose_error" in res:
                line += f"; poses within {res['max_pose_error']:.2e} m (SUMO: {res['max_sumo_error']:.2e} m) of the recording"
            print(line)
        if res.get("screenshot"):
            print(f"wrote {res['screenshot']}")
    except (RecordingError, ConfigError, ScenarioError, SumoNotFoundError, PolicyError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="levelk-sumo replay",
        description=replay_doc(),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_arguments(parser)
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    raise SystemExit(main())


def replay_doc() -> str:
    from levelk_sumo.evaluation import replay

    return replay.__doc__ or ""
