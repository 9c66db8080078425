"""Checkpoint files that load without running code.

``torch.load(..., weights_only=False)`` unpickles arbitrary objects, so a crafted ``.pt``
file runs code on load. Our checkpoints therefore hold only what PyTorch's weights-only
unpickler accepts: tensors, dicts, lists, tuples, strings, bytes, numbers, booleans and
None. NumPy arrays (environment states, replay buffers) are stored as
``{"__ndarray__": bytes, "dtype": str, "shape": list}`` and rebuilt on load; NumPy scalars
become Python numbers. Large uint8 arrays (camera images in replay buffers) are stored
zlib-compressed (``"codec": "zlib"``): rendered frames of flat colours shrink ~20x, so a
chapter-5 checkpoint of the ``long`` preset (64 px, four environments) takes 16 MB
instead of 212 MB and saves in 1.6 s; decompression stops at the size the shape
declares. Anything else is refused when saving, and a file that is not such a checkpoint
(truncated, random, a pickle of objects) is refused when loading with a
:class:`CheckpointError` naming it.
"""

from __future__ import annotations

import zlib
from pathlib import Path
from typing import Any

import numpy as np
import torch

from swarmdrl.io import atomic_write

#: Format version stored in every checkpoint (``"format"``).
FORMAT = 1
_ARRAY = "__ndarray__"
#: uint8 arrays of at least this many bytes are compressed
COMPRESS_MIN_BYTES = 1 << 20


class CheckpointError(ValueError):
    """A file is not a readable swarmdrl checkpoint (the message names the file)."""


def encode(obj: Any, where: str = "state") -> Any:
    """``obj`` with NumPy arrays and scalars replaced by weights-only-loadable values."""
    if isinstance(obj, np.ndarray):
        if obj.dtype.hasobject:
            raise TypeError(f"{where}: object arrays cannot be checkpointed safely")
        arr = np.ascontiguousarray(obj)
        out: dict[str, Any] = {
            _ARRAY: arr.tobytes(),
            "dtype": arr.dtype.str,
            "shape": list(arr.shape),
        }
        if arr.dtype == np.uint8 and arr.nbytes >= COMPRESS_MIN_BYTES:
            out.update({_ARRAY: zlib.compress(out[_ARRAY], 1), "codec": "zlib"})
        return out
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, dict):
        return {k: encode(v, f"{where}[{k!r}]") for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        items = [encode(v, f"{where}[{i}]") for i, v in enumerate(obj)]
        return items if isinstance(obj, list) else tuple(items)
    if obj is None or isinstance(obj, bool | int | float | str | bytes | torch.Tensor):
        return obj
    raise TypeError(f"{where}: {type(obj).__name__} cannot be checkpointed safely")


def decode(obj: Any) -> Any:
    """Inverse of :func:`encode`."""
    if isinstance(obj, dict):
        if _ARRAY in obj:
            dtype, shape, raw = np.dtype(obj["dtype"]), obj["shape"], obj[_ARRAY]
            if obj.get("codec") == "zlib":
                size = int(np.prod(shape)) * dtype.itemsize
                inflate = zlib.decompressobj()
                raw = inflate.decompress(raw, size)  # never more than the shape declares
                if len(raw) != size or inflate.unconsumed_tail or not inflate.eof:
                    raise ValueError(f"compressed array does not match its shape {shape}")
            elif obj.get("codec") is not None:
                raise ValueError(f"unknown array codec {obj['codec']!r} (allowed: 'zlib')")
            arr = np.frombuffer(raw, dtype=dtype)
            return arr.reshape(shape).copy()  # writable, owns its memory
        return {k: decode(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [decode(v) for v in obj]
    if isinstance(obj, tuple):
        return tuple(decode(v) for v in obj)
    return obj


def save_checkpoint(path: str | Path, state: dict[str, Any]) -> None:
    """Write ``state`` atomically to ``path`` (the old file stays until the new is whole)."""
    data = {"format": FORMAT, **encode(state)}
    atomic_write(path, lambda f: torch.save(data, f))


def load_checkpoint(path: str | Path, device: str = "cpu") -> dict[str, Any]:
    """Read a checkpoint written by :func:`save_checkpoint`, weights only.

    Raises:
        FileNotFoundError: no file at ``path``.
        CheckpointError: the file is not a swarmdrl checkpoint (empty, truncated, random
            bytes, or a pickle holding anything but tensors and plain values).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint {path}: no such file")
    try:
        data = torch.load(path, map_location=device, weights_only=True)
    except Exception as e:  # unpickling errors of every kind: all mean "not ours"
        reason = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise CheckpointError(
            f"checkpoint {path}: not a readable swarmdrl checkpoint (loaded weights-only; "
            f"{reason[:200]})"
        ) from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise CheckpointError(
            f"checkpoint {path}: not a swarmdrl checkpoint of format {FORMAT} "
            f"(got {type(data).__name__} with format {data.get('format') if isinstance(data, dict) else None!r})"
        )
    try:
        return decode(data)
    except (ValueError, TypeError, zlib.error) as e:
        raise CheckpointError(f"checkpoint {path}: a stored array is damaged ({e})") from None


def require(state: dict[str, Any], path: str | Path, *keys: str) -> None:
    """Raise :class:`CheckpointError` naming ``path`` unless ``state`` has ``keys``."""
    missing = [k for k in keys if k not in state]
    if missing:
        raise CheckpointError(f"checkpoint {path}: missing {', '.join(missing)}")
