"""GIF writing with a progress bar (the demo's and the evaluation's films).

Needs Pillow (with the ``render`` extra's matplotlib and imageio); the bar is tqdm's when it is
installed (the ``render`` and ``train`` extras), else nothing is shown.
"""

from __future__ import annotations

import numpy as np

__all__ = ["progress_bar", "save_gif"]


class _NullBar:
    """:func:`progress_bar` when nothing is shown: ``update`` and ``close`` do nothing."""

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def update(self, n=1):
        pass

    def close(self):
        pass


def progress_bar(total: int, desc: str | None, unit: str = "step", leave: bool = True):
    """A tqdm bar of ``total`` ``unit`` described by ``desc``; with ``desc`` None (no progress
    asked) or without tqdm, a bar that shows nothing. Either has ``update(n)`` and ``close()``
    and is a context manager."""
    if not desc:
        return _NullBar()
    try:
        from tqdm.auto import tqdm
    except ImportError:  # pragma: no cover (tqdm comes with the render and train extras)
        return _NullBar()
    return tqdm(total=total, desc=str(desc), unit=unit, leave=leave)


def save_gif(path: str, frames, frame_ms: float, desc: str | None = None) -> str:
    """Write ``frames`` ((H, W, 3) uint8 arrays) as a looping GIF of ``frame_ms`` milliseconds
    per frame; ``desc``: show a progress bar over the frames (their palette conversion is the
    slow part: about 25 ms per 480 x 480 frame). Returns ``path``.

    The frames are converted as Pillow's GIF writer (and imageio's) does, to an adaptive
    256-colour palette each, so the file is the same as ``imageio.mimsave``'s."""
    from PIL import Image

    frames = list(frames)
    if not frames:
        raise ValueError("save_gif: no frames to write")
    if not (np.isfinite(frame_ms) and frame_ms > 0):
        raise ValueError(f"save_gif: frame_ms must be finite and > 0, got {frame_ms!r}")
    images = []
    with progress_bar(len(frames), desc, unit="frame") as bar:
        for f in frames:
            images.append(Image.fromarray(np.asarray(f, np.uint8)).convert(
                "P", palette=Image.Palette.ADAPTIVE))
            bar.update(1)
    images[0].save(path, save_all=True, append_images=images[1:], duration=round(frame_ms),
                   loop=0)
    return path
