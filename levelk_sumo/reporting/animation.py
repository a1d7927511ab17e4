"""Animated GIFs of recorded episodes: top-down frames drawn with numpy (no SUMO, no display).

``python -m levelk_sumo.cli replay RECORDING --gif FILE [--fps 10] [--every 1] [--first-step A] [--last-step B]``

* one GIF frame per ``every``-th recorded 0.1 s step of ``A..B`` (inclusive; ``B`` defaults to
  the last step and is clipped to it), shown for ``1/fps`` s: ``--every 1 --fps 10`` is real time;
* each frame is :func:`levelk_sumo.sim.render.draw_scene` of that step (cars coloured by level as
  in the env, :func:`levelk_sumo.rules.car_colours`) in a window ``view_length`` m long that
  follows the ego (the ego's x at the window's centre), over the caption strip: the time,
  the colour legend, the seed and the episode's outcome;
* frames are ``width`` x ``height`` px (:func:`frame_size`): ``width`` (default 640) spans
  ``view_length`` m (default 80), and ``height = CAPTION_HEIGHT + int((road width + 2 margin)
  * width / view_length)`` (the whole road, ``margin`` m of verge on either side): 640 x 98 px
  for the 2-lane, 3-m-lane merge scenario;
* the GIF has one fixed palette of the scene's few colours (no dithering, exact colours), so a
  15 s merge at 10 frames per second stays well under 1 MB.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from levelk_sumo.envs.recording import Recording
from levelk_sumo.errors import ConfigError
from levelk_sumo.rules import BLOCKED_COLOUR, EGO_COLOUR, LEVEL_COLOURS, car_colours
from levelk_sumo.sim.render import GRASS, MARKING, ROAD, draw_scene
from levelk_sumo.sim.road import RoadGeometry

WIDTH = 640  # px
VIEW_LENGTH = 80.0  # m of road across the frame
MARGIN = 2.0  # m of verge above and below the road
CAPTION_HEIGHT = 18  # px
MAX_FPS = 50  # GIF durations are in 1/100 s; viewers slow down shorter ones
CAPTION_BG = np.array([32, 32, 40], dtype=np.uint8)
CAPTION_TEXT = np.array([235, 235, 235], dtype=np.uint8)
# every colour a frame holds: its palette (index order)
PALETTE = np.vstack(
    [GRASS, ROAD, MARKING, CAPTION_BG, CAPTION_TEXT, EGO_COLOUR[:3], BLOCKED_COLOUR[:3], LEVEL_COLOURS[:, :3]]
).astype(np.uint8)


@dataclass(frozen=True)
class GifResult:
    """What :func:`write_gif` wrote: the file, its frame count, (width, height) [px], its size [bytes],
    and the recorded steps it shows."""

    path: Path
    frames: int
    size: tuple[int, int]
    bytes: int
    steps: range


def frame_steps(n_frames: int, first: int = 0, last: int | None = None, every: int = 1) -> range:
    """The recorded steps a GIF shows: every ``every``-th of ``first..last`` (``last`` clipped to the end).

    An empty or out-of-range request is a ConfigError naming the options and the valid steps.
    """
    if isinstance(every, bool) or int(every) != every or every < 1:
        raise ConfigError(f"--every must be a whole number of steps >= 1, got {every}")
    end = n_frames - 1
    last = end if last is None else min(int(last), end)
    if not 0 <= first <= last:
        raise ConfigError(
            f"--first-step {first} .. --last-step {last} is an empty range: the recording has steps 0..{end}"
        )
    return range(int(first), last + 1, int(every))


def _pixels_per_metre(width: int, view_length: float) -> float:
    if isinstance(width, bool) or int(width) != width or width < 16 or not view_length > 0:
        raise ConfigError(
            f"the GIF needs a width >= 16 px and a view length > 0 m, got {width} px, {view_length} m"
        )
    return width / view_length


def frame_size(
    road: RoadGeometry,
    width: int = WIDTH,
    view_length: float = VIEW_LENGTH,
    margin: float = MARGIN,
    caption: bool = True,
) -> tuple[int, int]:
    """(width, height) [px] of the frames of a road (see the module docstring)."""
    ppm = _pixels_per_metre(width, view_length)
    road_px = int((road.y_max - road.y_min + 2 * margin) * ppm)
    return int(width), road_px + (CAPTION_HEIGHT if caption else 0)


def recording_road(rec: Recording) -> RoadGeometry:
    """The road of the recording's scenario (read from its .net.xml with sumolib: SUMO need not run)."""
    from levelk_sumo.sumo.scenarios import load_road_geometry, scenario_files

    return load_road_geometry(scenario_files(rec.meta.get("scenario", "merge")).net)


def _font(size: int):
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size=size)
    except (TypeError, OSError, ImportError):  # Pillow without FreeType: the fixed bitmap font
        return ImageFont.load_default()


class _Caption:
    """The caption strip: the time (per frame) on the left, the legend and the outcome (once) after it."""

    text = tuple(int(c) for c in CAPTION_TEXT)

    def __init__(self, rec: Recording, width: int):
        from PIL import Image

        self.font = _font(11)
        self.strip = Image.new("RGB", (width, CAPTION_HEIGHT), tuple(int(c) for c in CAPTION_BG))
        draw = self._draw(self.strip)
        driver = np.asarray(rec.arrays["driver"])
        levels = sorted({int(d) for d in driver if d >= 0})
        items = [("ego", EGO_COLOUR), ("blocked", BLOCKED_COLOUR)] + [
            (f"L{lv}", LEVEL_COLOURS[min(lv, len(LEVEL_COLOURS) - 1)]) for lv in levels
        ]
        x = 72  # after the time
        mid = CAPTION_HEIGHT // 2
        for label, colour in items:
            draw.rectangle(
                [x, mid - 4, x + 12, mid + 4],
                fill=tuple(int(c) for c in colour[:3]),
                outline=tuple(int(c) for c in CAPTION_TEXT) if label == "blocked" else None,
            )
            draw.text((x + 16, mid), label, font=self.font, fill=self.text, anchor="lm")
            x += 22 + int(draw.textlength(label, font=self.font)) + 8
        meta = rec.meta
        time = np.asarray(rec.arrays["time"])
        end = f" at {time[-1]:.1f} s" if meta.get("outcome") else ""
        right = f"seed {meta.get('seed')}: {meta.get('outcome') or 'unfinished'}{end}"
        draw.text((width - 6, mid), right, font=self.font, fill=self.text, anchor="rm")
        self.mid = mid

    @staticmethod
    def _draw(img):
        from PIL import ImageDraw

        draw = ImageDraw.Draw(img)
        draw.fontmode = "1"  # no anti-aliasing: the caption stays within the palette
        return draw

    def render(self, t: float) -> np.ndarray:
        img = self.strip.copy()
        self._draw(img).text((6, self.mid), f"t = {t:4.1f} s", font=self.font, fill=self.text, anchor="lm")
        return np.asarray(img)


def render_frames(
    rec: Recording,
    steps: range,
    width: int = WIDTH,
    view_length: float = VIEW_LENGTH,
    margin: float = MARGIN,
    caption: bool = True,
    road: RoadGeometry | None = None,
) -> Iterator[np.ndarray]:
    """(height, width, 3) uint8 RGB frames of the given recorded steps, the window following the ego."""
    road = recording_road(rec) if road is None else road
    vehicle = rec.env_config().vehicle
    ppm = _pixels_per_metre(width, view_length)
    span = (width + 0.5) / ppm  # draw_scene's int(span * ppm) is exactly `width`
    a = rec.arrays
    colours = car_colours(a["driver"])
    strip = _Caption(rec, width) if caption else None
    for k in steps:
        x = np.asarray(a["x"][k], dtype=float)
        img = draw_scene(
            x,
            a["y"][k],
            a["heading"][k],
            colours,
            road,
            vehicle,
            centre_x=float(x[0]),
            view_length=span,
            pixels_per_metre=ppm,
            margin=margin,
        )
        yield img if strip is None else np.concatenate([strip.render(float(a["time"][k])), img], axis=0)


def to_palette(frame: np.ndarray):
    """A palette ('P') PIL image of an RGB frame; colours outside :data:`PALETTE` go to the nearest entry."""
    from PIL import Image

    flat = frame.reshape(-1, 3).astype(np.int32)
    code = (flat[:, 0] << 16) | (flat[:, 1] << 8) | flat[:, 2]
    pal = PALETTE.astype(np.int32)
    pal_code = (pal[:, 0] << 16) | (pal[:, 1] << 8) | pal[:, 2]
    order = np.argsort(pal_code)
    pos = np.clip(np.searchsorted(pal_code[order], code), 0, len(pal_code) - 1)
    index = order[pos]
    miss = pal_code[index] != code
    if miss.any():
        index[miss] = np.argmin(((flat[miss, None, :] - pal[None]) ** 2).sum(axis=2), axis=1)
    img = Image.fromarray(index.astype(np.uint8).reshape(frame.shape[:2]), "P")
    img.putpalette(PALETTE.reshape(-1).tolist())
    return img


def check_gif_path(path: str | Path) -> Path:
    """The GIF's path, or a ConfigError naming it: it must end in .gif, in an existing folder, and not be a folder."""
    path = Path(path)
    if path.suffix.lower() != ".gif":
        raise ConfigError(f"--gif {path}: the file name must end in .gif")
    if path.is_dir():
        raise ConfigError(f"--gif {path} is a folder, not a file")
    if not path.parent.is_dir():
        raise ConfigError(f"--gif {path}: folder {path.parent} not found")
    return path


def write_gif(
    rec: Recording,
    path: str | Path,
    first: int = 0,
    last: int | None = None,
    every: int = 1,
    fps: float = 10.0,
    width: int = WIDTH,
    view_length: float = VIEW_LENGTH,
    margin: float = MARGIN,
    caption: bool = True,
) -> GifResult:
    """Write the recorded steps ``first..last`` (every ``every``-th) of ``rec`` as a looping GIF at ``fps``.

    A bad path, an empty range or bad options are a ConfigError naming them (nothing is written then).
    """
    path = check_gif_path(path)
    if isinstance(fps, bool) or not 0 < fps <= MAX_FPS:
        raise ConfigError(f"--fps must be in (0, {MAX_FPS}], got {fps}")
    steps = frame_steps(rec.n_frames, first, last, every)
    road = recording_road(rec)
    size = frame_size(road, width, view_length, margin, caption)
    frames = [to_palette(f) for f in render_frames(rec, steps, width, view_length, margin, caption, road)]
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        frames[0].save(
            tmp,
            format="GIF",
            save_all=True,
            append_images=frames[1:],
            duration=int(round(1000 / fps)),
            loop=0,
            optimize=False,
        )
        os.replace(tmp, path)
    except OSError as exc:
        raise ConfigError(f"cannot write the GIF {path} ({exc.strerror or exc})") from None
    finally:
        tmp.unlink(missing_ok=True)
    return GifResult(path=path, frames=len(frames), size=size, bytes=path.stat().st_size, steps=steps)
