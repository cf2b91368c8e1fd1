"""GIF writing with a progress bar (the demo's and the evaluation's films).

Needs Pillow (with the ``render`` extra's matplotlib and imageio); the bar is tqdm's when it is
installed (the ``render`` and ``train`` extras), else nothing is shown.
"""

from __future__ import annotations

import contextlib

import numpy as np

__all__ = ["progress_bar", "save_gif"]


def progress_bar(total: int, desc: str, unit: str = "step", leave: bool = True):
    """A tqdm bar of ``total`` ``unit`` (a null context without tqdm). Use as
    ``with progress_bar(...) as bar: ... bar.update(1)``."""
    try:
        from tqdm.auto import tqdm
    except ImportError:  # pragma: no cover (tqdm comes with the render and train extras)
        class _Null(contextlib.nullcontext):
            def update(self, n=1):
                pass

        return _Null()
    return tqdm(total=total, desc=desc, unit=unit, leave=leave)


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
    bar = progress_bar(len(frames), desc, unit="frame") if desc else contextlib.nullcontext()
    with bar:
        for f in frames:
            images.append(Image.fromarray(np.asarray(f, np.uint8)).convert(
                "P", palette=Image.Palette.ADAPTIVE))
            if desc:
                bar.update(1)  # type: ignore[union-attr]
    images[0].save(path, save_all=True, append_images=images[1:], duration=round(frame_ms),
                   loop=0)
    return path
