"""msgpack with numpy arrays, byte-compatible with openpi's ``openpi_client.msgpack_numpy``.

An array travels as the map ``{b"__ndarray__": True, b"data": <raw bytes>, b"dtype": <dtype.str>,
b"shape": <list>}`` and a numpy scalar as ``{b"__npgeneric__": True, b"data": <item>, b"dtype":
...}``, with bytes keys, as openpi writes them. Object, void and complex arrays are refused:
nothing is ever pickled, so a frame cannot run code on the receiver. openpi's own module pins
``numpy<2``, which is why this one exists; ``tests/test_serving.py`` checks that each side
decodes the other's frames.
"""

from __future__ import annotations

from typing import Any

import msgpack
import numpy as np

_REFUSED_KINDS = ("V", "O", "c")  # void (structured), object, complex: not portable, or pickled


class CodecError(ValueError):
    """A value that cannot be encoded, or bytes that are not a valid frame."""


def _encode(obj: Any) -> Any:
    if isinstance(obj, (np.ndarray, np.generic)) and obj.dtype.kind in _REFUSED_KINDS:
        raise CodecError(f"cannot send a numpy value of dtype {obj.dtype} (object, void and complex are refused)")
    if isinstance(obj, np.ndarray):
        return {b"__ndarray__": True, b"data": obj.tobytes(), b"dtype": obj.dtype.str, b"shape": obj.shape}
    if isinstance(obj, np.generic):
        return {b"__npgeneric__": True, b"data": obj.item(), b"dtype": obj.dtype.str}
    raise CodecError(f"cannot send a value of type {type(obj).__name__}")


def _decode(obj: dict) -> Any:
    if b"__ndarray__" in obj:
        dtype = _dtype(obj.get(b"dtype"))
        shape = obj.get(b"shape")
        data = obj.get(b"data")
        if not isinstance(shape, (list, tuple)) or not all(isinstance(n, int) and n >= 0 for n in shape):
            raise CodecError(f"array frame with a bad shape {shape!r}")
        if not isinstance(data, bytes) or len(data) != dtype.itemsize * int(np.prod(shape, dtype=np.int64)):
            raise CodecError(f"array frame's data does not hold a {dtype} array of shape {tuple(shape)}")
        # A writable copy: the receiver owns its arrays (np.frombuffer alone would be read-only).
        return np.frombuffer(data, dtype=dtype).reshape(shape).copy()
    if b"__npgeneric__" in obj:
        return _dtype(obj.get(b"dtype")).type(obj.get(b"data"))
    return obj


def _dtype(text: Any) -> np.dtype:
    try:
        dtype = np.dtype(text)
    except TypeError as e:
        raise CodecError(f"bad dtype {text!r} in an array frame: {e}") from None
    if dtype.kind in _REFUSED_KINDS:
        raise CodecError(f"refused dtype {dtype} in an array frame")
    return dtype


def packb(obj: Any) -> bytes:
    """Encode ``obj`` (dicts, lists, str, numbers, bytes, numpy arrays and scalars)."""
    try:
        return msgpack.packb(obj, default=_encode)
    except CodecError:
        raise
    except (TypeError, ValueError, OverflowError) as e:
        raise CodecError(f"cannot encode the message: {e}") from None


def unpackb(data: bytes) -> Any:
    """Decode a frame made by :func:`packb` or by openpi's ``msgpack_numpy.packb``."""
    try:
        return msgpack.unpackb(data, object_hook=_decode, strict_map_key=False)
    except CodecError:
        raise
    except Exception as e:  # msgpack raises several unrelated types for bad input
        raise CodecError(f"not a msgpack frame: {type(e).__name__}: {e}") from None
