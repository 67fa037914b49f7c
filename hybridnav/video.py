"""Videos of a mission: frames of :mod:`hybridnav.render` written to an MP4 or a GIF, atomically.

* :class:`VideoWriter`: MP4 through imageio's ffmpeg plugin (``imageio-ffmpeg`` ships the ffmpeg
  binary in its wheel: nothing to install on the machine), GIF through Pillow (no ffmpeg).  The
  video is written through :func:`hybridnav.atomic.replacing` (a temporary file beside the output,
  renamed over it when complete), so an interrupted or failed write leaves nothing half-written
  (and any earlier file intact).
* :class:`MissionRecorder`: a mission played by controllers (``hybridnav run --video``), a frame
  per cycle with the decisions' modes and targets, the drones' trails.
* :func:`history_pictures`: the history of a supervisor state file played back
  (``hybridnav video STATE.json``), refused whole, before anything is written, when any part of
  the file does not validate.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping, Sequence
from contextlib import ExitStack
from pathlib import Path
from typing import Any

import numpy as np

from hybridnav.atomic import replacing
from hybridnav.checks import integer
from hybridnav.errors import HybridnavError
from hybridnav.render import TRAIL_CYCLES, Picture, picture_of, trails_of
from hybridnav.world.state import SNAPSHOT_FORMAT, World

VIDEO_SUFFIXES = (".mp4", ".gif")
#: frames per second, accepted range
MIN_FPS, MAX_FPS = 1, 60
#: Pillow writes a GIF from every frame held in memory (one byte a pixel): at most this many pixels
MAX_GIF_PIXELS = 200_000_000


def check_video_path(path: str | Path) -> Path:
    """An output path ending in .mp4 or .gif whose directory exists (writability is proved by
    :class:`VideoWriter` creating its temporary file there)."""
    p = Path(path)
    if p.suffix.lower() not in VIDEO_SUFFIXES:
        raise HybridnavError(f"a video must be a .mp4 or .gif file, got {str(p)!r}")
    if p.is_dir():
        raise HybridnavError(f"cannot write video {str(p)!r}: it is a directory")
    if not p.parent.is_dir():
        raise HybridnavError(f"cannot write video {str(p)!r}: directory {str(p.parent)!r} does not exist")
    return p


def check_fps(value: Any) -> int:
    """A frame rate: an integer in [MIN_FPS, MAX_FPS]."""
    return integer("frames per second", value, MIN_FPS, MAX_FPS)


class VideoWriter:
    """Frames (H, W, 3) uint8 to ``path`` (.mp4 or .gif); use as a context manager.

    The temporary file is created at construction, so an unwritable output is refused before any
    work is done.  Leaving the ``with`` block by an exception (an interrupt included) deletes it.

    Args:
        path: the output, ``.mp4`` or ``.gif`` (:func:`check_video_path`).
        fps: frames per second (:func:`check_fps`).
        expected: (at most this many frames, of this shape) to refuse a GIF too large for memory now.
    """

    def __init__(self, path: str | Path, fps: int = 10, expected: tuple[int, tuple[int, ...]] | None = None) -> None:
        self.path = check_video_path(path)
        self.fps = check_fps(fps)
        self.kind = self.path.suffix.lower()[1:]
        self.frames = 0
        if expected is not None:
            # (at most this many frames, of this shape): refused now, not after the mission was played
            self.check_budget(*expected)
        # The temporary file lives as long as this writer: close() completes the replacement,
        # abort() throws into it, which removes the file.
        self._replacing = ExitStack()
        try:
            self._tmp = self._replacing.enter_context(replacing(self.path))
        except OSError as e:
            raise HybridnavError(f"cannot write video {str(self.path)!r}: {e.strerror or e}") from None
        self._gif: list[Any] = []
        self._mp4: Any = None
        self._shape: tuple[int, ...] | None = None

    def check_budget(self, n_frames: int, shape: tuple[int, ...]) -> None:
        """Refuse a GIF whose frames would not fit the memory Pillow needs to write it."""
        pixels = n_frames * shape[0] * shape[1]
        if self.kind == "gif" and pixels > MAX_GIF_PIXELS:
            raise HybridnavError(
                f"a GIF of up to {n_frames} frames of {shape[1]}x{shape[0]} would need {pixels / 1e6:.0f} MB of "
                f"memory (at most {MAX_GIF_PIXELS / 1e6:.0f}): take a frame every more cycles, a smaller frame size, "
                "or write an .mp4")

    def add(self, frame: np.ndarray) -> None:
        if self._shape is None:
            self._shape = frame.shape
        elif frame.shape != self._shape:
            raise ValueError(f"frame shape {frame.shape} differs from the first frame's {self._shape}")
        if self.kind == "gif":
            from PIL import Image

            # One adaptive palette per frame (a GIF frame has 256 colours; ours use far fewer).
            self._gif.append(Image.fromarray(frame).quantize(256, method=Image.Quantize.MEDIANCUT,
                                                             dither=Image.Dither.NONE))
        else:
            h, w = frame.shape[:2]
            if h % 2 or w % 2:   # yuv420p needs even sides: pad with the last row / column
                frame = np.pad(frame, ((0, h % 2), (0, w % 2), (0, 0)), mode="edge")
            if self._mp4 is None:
                self._mp4 = _mp4_writer(self._tmp, frame.shape, self.fps)
            try:
                self._mp4.send(np.ascontiguousarray(frame))
            except OSError as e:   # ffmpeg gone (a full disk, a killed encoder)
                self.abort()
                raise HybridnavError(f"cannot write video {str(self.path)!r}: {e}") from None
        self.frames += 1

    def close(self) -> Path:
        """Finish the file and move it into place; returns the output path."""
        if not self.frames:
            self.abort()
            raise HybridnavError(f"no frame to write to {str(self.path)!r}")
        try:
            if self.kind == "gif":
                first, *rest = self._gif
                first.save(self._tmp, format="GIF", save_all=True, append_images=rest, loop=0,
                           duration=round(1000 / self.fps))
                self._gif = []
            else:
                self._mp4.close()
                self._mp4 = None
            self._replacing.close()   # fsync, then the rename over the output
        except OSError as e:
            self.abort()
            raise HybridnavError(f"cannot write video {str(self.path)!r}: {e.strerror or e}") from None
        except BaseException:
            self.abort()
            raise
        return self.path

    def abort(self) -> None:
        """Drop the temporary file (nothing is left at the output path)."""
        if self._mp4 is not None:
            try:
                self._mp4.close()
            except Exception:  # the file is deleted anyway: a broken encoder must not hide the first error
                pass
            self._mp4 = None
        self._gif = []
        # Ends the replacement as if by an error: the temporary file is removed (a second abort is a no-op).
        self._replacing.__exit__(HybridnavError, HybridnavError("video aborted"), None)

    def __enter__(self) -> "VideoWriter":
        return self

    def __exit__(self, exc_type: Any, *exc: Any) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


def _mp4_writer(path: Path, shape: tuple[int, ...], fps: int) -> Any:
    """A started imageio-ffmpeg frame sink (``send(frame)``, ``close()``) writing H.264 in MP4 to ``path``.

    The settings imageio's FFMPEG plugin passes for ``codec="libx264", pixelformat="yuv420p",
    macro_block_size=1``; called directly because that plugin refuses a file name that does not
    end in a video suffix, and the atomic writer's temporary file ends in ".tmp" (so the container
    is named too: ffmpeg would infer it from the name).
    """
    import imageio_ffmpeg

    gen = imageio_ffmpeg.write_frames(str(path), (shape[1], shape[0]), pix_fmt_in="rgb24", pix_fmt_out="yuv420p",
                                      fps=fps, quality=None, codec="libx264", macro_block_size=1,
                                      ffmpeg_log_level="error", output_params=["-f", "mp4"])
    gen.send(None)   # starts ffmpeg
    return gen


def heading_of(world: World, decisions: Mapping[int, Any]) -> tuple[np.ndarray, tuple[str, ...]]:
    """Where each drone heads and the mode that decided, the supervisor's rule: the decision's target
    (a fictitious one while avoiding), else the drone's focus; ``decisions`` maps a drone to its
    latest decision (anything with ``mode`` and ``target``)."""
    n, D = world.n_drones, world.dims
    heading = np.full((n, D), np.nan)
    modes = []
    for i in range(n):
        d = decisions.get(i)
        mode = d.mode if d is not None else "learned"
        modes.append(mode)
        if not world.alive[0, i]:
            continue
        if d is not None and d.target is not None and d.mode != "manual":
            heading[i] = d.target
        elif world.focus_valid[0, i]:
            heading[i] = world.focus[0, i]
    return heading, tuple(modes)


class MissionRecorder:
    """Pictures of a mission played on one world, a frame every ``every`` cycles (and the last)."""

    def __init__(self, writer: VideoWriter, renderer: Any, every: int = 1) -> None:
        self.writer = writer
        self.renderer = renderer
        self.every = integer("cycles between frames", every, 1)
        self._trail: deque[tuple[np.ndarray, np.ndarray]] = deque(maxlen=TRAIL_CYCLES)
        self._latest: dict[int, Any] = {}
        self._pending: Picture | None = None

    def add(self, world: World, decisions: Mapping[int, Any] | None = None) -> None:
        """Note the world after a cycle (or at the start) with the decisions just taken."""
        self._latest.update(decisions or {})
        self._trail.append((world.pos[0].copy(), world.alive[0].copy()))
        heading, modes = heading_of(world, self._latest)
        pic = picture_of(world, trails=trails_of([p for p, _ in self._trail], [a for _, a in self._trail]),
                         modes=modes, heading=heading)
        if int(world.cycle[0]) % self.every == 0:
            self.writer.add(self.renderer.render(pic))
            self._pending = None
        else:
            self._pending = pic

    def finish(self) -> None:
        """Write the last state if it fell between two frames (a video ends where the mission did)."""
        if self._pending is not None:
            self.writer.add(self.renderer.render(self._pending))
            self._pending = None


# ----- a state file's history ----------------------------------------------------------------------

def history_pictures(path: str | Path) -> list[Picture]:
    """The history of a supervisor state file (``Session.save_file``) as pictures, oldest first.

    Refuses (HybridnavError, naming the file and the frame) a file that is not a session state, and
    one whose history is missing or has any frame that does not validate as a world of the file's
    scenario (:func:`hybridnav.session.read_history`, then every check of ``World.from_dict``).
    """
    from hybridnav.session import read_history, read_state_document

    p = Path(path)
    doc = read_state_document(p)
    world_doc = doc.get("world")
    try:
        current = World.from_dict(world_doc)
    except HybridnavError as e:
        raise HybridnavError(f"{p.name}: {e}") from None
    assert isinstance(world_doc, dict)
    history = doc.get("history")
    if not isinstance(history, list) or not history:
        raise HybridnavError(f"{p.name} holds no history to play back (a state file saved before hybridnav "
                             "kept one); load it in the supervisor and save it again")
    frames = read_history(history, current.config, p.name)
    pictures: list[Picture] = []
    trail: deque[tuple[np.ndarray, np.ndarray]] = deque(maxlen=TRAIL_CYCLES)
    last = None
    for k, (_arrays, latest) in enumerate(frames):
        try:
            world = World.from_dict({"format": SNAPSHOT_FORMAT, "config": world_doc["config"],
                                     "arrays": history[k]["arrays"], "rngs": world_doc["rngs"]})
        except HybridnavError as e:
            raise HybridnavError(f"{p.name}: history frame {k}: {e}") from None
        decisions = {i: _Shown(*d) for i, d in enumerate(latest) if d is not None}
        if last is not None and not np.array_equal(world.obstacles, last.obstacles):
            trail.clear()   # another mission of the same scenario was loaded: its trails start anew
        trail.append((world.pos[0].copy(), world.alive[0].copy()))
        heading, modes = heading_of(world, decisions)
        pictures.append(picture_of(world, trails=trails_of([q for q, _ in trail], [a for _, a in trail]),
                                   modes=modes, heading=heading))
        last = world
    return pictures


class _Shown:
    """A decision as a history frame stores it (mode and target only)."""

    __slots__ = ("mode", "target")

    def __init__(self, mode: str, target: Sequence[float] | None) -> None:
        self.mode = mode
        self.target = target


__all__ = ["VIDEO_SUFFIXES", "MissionRecorder", "VideoWriter", "check_fps", "check_video_path", "heading_of",
           "history_pictures"]
