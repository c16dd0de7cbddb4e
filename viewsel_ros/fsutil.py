"""Files written whole or not at all, and the one PNG encoder.

Every file or directory the package writes for a user (bundles, reports, JSON, YAML sidecars,
feature-cache entries, heat-map galleries, bags) is first written to a temporary sibling and then
renamed over its final name, so an interrupted run never leaves half a file under a real name.
That rule lives here: :func:`atomic_write` for a file, :func:`staged_dir` for a directory.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

from viewsel_ros.errors import ImageError

__all__ = ["atomic_write", "png_bytes", "replace_dir", "staged_dir", "write_json"]


def atomic_write(path: str | os.PathLike[str], data: bytes | str | Callable[[BinaryIO], None],
                 *, mode: int = 0o644) -> Path:
    """Write ``data`` to ``path`` through a temporary sibling renamed over it (``os.replace``).

    Args:
        path: the file to (over)write; its directory is created if missing.
        data: bytes, text (UTF-8), or a callable that writes into the open binary file.
        mode: permission bits of the result.

    Returns:
        ``path`` as a :class:`~pathlib.Path`.

    Raises:
        OSError: the directory or the file cannot be written (nothing is left behind); callers
            turn it into their own one-line error.
    """
    path = Path(path)
    parent = path.parent if str(path.parent) else Path(".")
    parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            if callable(data):
                data(fh)
            else:
                fh.write(data.encode("utf-8") if isinstance(data, str) else data)
        os.chmod(tmp, mode)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def write_json(path: str | os.PathLike[str], obj: Any) -> Path:
    """Write ``obj`` as indented JSON (:func:`atomic_write`)."""
    return atomic_write(path, json.dumps(obj, indent=2, sort_keys=False) + "\n")


def replace_dir(new: str | os.PathLike[str], out: str | os.PathLike[str]) -> None:
    """Rename the directory ``new`` to ``out``; an existing ``out`` is removed only once the rename
    succeeded (on failure it is put back).

    Raises:
        OSError: the rename failed (``out`` is as it was).
    """
    new, out = Path(new), Path(out)
    old: Path | None = None
    try:
        if out.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{out.name}.old.", dir=out.parent))
            out.replace(old / out.name)
        new.replace(out)
    except OSError:
        if old is not None and (old / out.name).exists() and not out.exists():
            (old / out.name).replace(out)
        raise
    finally:
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)


@contextmanager
def staged_dir(out: str | os.PathLike[str]) -> Iterator[Path]:
    """A temporary sibling directory of ``out`` to fill; on a clean exit it replaces ``out``
    (:func:`replace_dir`), on an exception it is removed and ``out`` is untouched.

    Raises:
        OSError: the staging directory cannot be made, or the final rename failed.
    """
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        yield tmp
        replace_dir(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def png_bytes(image: np.ndarray, *, level: int = 3, where: str = "png") -> bytes:
    """PNG file contents of a uint8 (H, W, 3) RGB or (H, W) grey image.

    Args:
        image: the pixels (RGB order for colour).
        level: zlib compression level 0..9.
        where: named in the error.

    Raises:
        ImageError: not a uint8 grey or RGB image, or OpenCV could not encode it.
    """
    import cv2

    a = np.asarray(image)
    if a.dtype != np.uint8 or not (a.ndim == 2 or (a.ndim == 3 and a.shape[2] == 3)):
        raise ImageError(where, f"expected a uint8 (H, W) or (H, W, 3) image, got {a.dtype} {a.shape}",
                         "pass uint8 grey or RGB pixels")
    if a.ndim == 3:
        a = cv2.cvtColor(np.ascontiguousarray(a), cv2.COLOR_RGB2BGR)
    ok, buf = cv2.imencode(".png", np.ascontiguousarray(a), [cv2.IMWRITE_PNG_COMPRESSION, int(level)])
    if not ok:  # pragma: no cover - cv2 fails only on shapes rejected above
        raise ImageError(where, "OpenCV could not encode the image as PNG", "pass uint8 grey or RGB pixels")
    return buf.tobytes()
