"""A data-only encoding of an FMU instance's Python state (``fmi2GetFMUstate`` / ``fmi2SerializeFMUstate``).

The state of a block is numbers, strings and containers of them: numpy arrays, dicts of arrays, a random
generator's ``bit_generator.state`` (a dict of large integers). This module writes such a tree as typed records and
reads it back building nothing but those types, so bytes handed in by a host (``fmi2DeSerializeFMUstate``) can
never run code, unlike ``pickle``. Anything else (an object, a function, a set) is refused when the state is
encoded, naming where in the tree it sits.

Format (all integers little-endian)::

    payload := MAGIC(4 bytes "CFS1") record
    record  := tag(1 byte) body
      "N"  None            "T" / "F"  True / False
      "i"  int             u8 n, n bytes two's complement (n <= 64)
      "f"  float           8 bytes IEEE 754 binary64
      "s"  str             u32 n, n bytes UTF-8
      "l"  list            u32 n, n records
      "t"  tuple           u32 n, n records
      "d"  dict            u32 n, n x (str record, record)   (keys are str)
      "a"  numpy array     u8 dtype code (see _DTYPES), u8 ndim, ndim x u32 shape, raw little-endian data

:func:`decode` checks every length against the bytes left before it allocates, limits nesting to
:data:`MAX_DEPTH`, and rejects trailing bytes; every failure is a :class:`StateFormatError` saying where.
:func:`same_structure` compares two decoded trees (types, dict keys, lengths, array dtypes and shapes), so a
restored state can be checked against the one its instance holds before any value of it is used.
"""
from __future__ import annotations

import math
import struct
from typing import Any

MAGIC = b"CFS1"
MAX_DEPTH = 32
MAX_INT_BYTES = 64
#: numpy dtype strings allowed in arrays, by their one-byte code
_DTYPES = {1: "<f8", 2: "<i8", 3: "<i4", 4: "<u8", 5: "<u4", 6: "|b1", 7: "<f4", 8: "|u1"}
_CODES = {v: k for k, v in _DTYPES.items()}
_U32 = struct.Struct("<I")
_F64 = struct.Struct("<d")


class StateFormatError(ValueError):
    """Bytes that are not a state this module wrote, or a state holding something that is not data."""


# --- encoding --------------------------------------------------------------------------------------------------
def encode(value: Any) -> bytes:
    """The records of ``value`` (see the module docstring); raises :class:`StateFormatError` naming the first part
    that is not data, e.g. ``state['block']['sensors'][0]: a Generator is not data``."""
    out = bytearray(MAGIC)
    _encode(value, out, "state", 0)
    return bytes(out)


def _encode(value: Any, out: bytearray, where: str, depth: int) -> None:
    if depth > MAX_DEPTH:
        raise StateFormatError(f"{where}: nested deeper than {MAX_DEPTH} levels")
    if value is None:
        out += b"N"
    elif value is True or value is False:
        out += b"T" if value else b"F"
    elif isinstance(value, int):
        _encode_int(int(value), out, where)
    elif isinstance(value, float):
        out += b"f" + _F64.pack(float(value))
    elif isinstance(value, str):
        data = value.encode("utf-8")
        out += b"s" + _U32.pack(len(data)) + data
    elif isinstance(value, (list, tuple)):
        out += (b"l" if isinstance(value, list) else b"t") + _U32.pack(len(value))
        for k, item in enumerate(value):
            _encode(item, out, f"{where}[{k}]", depth + 1)
    elif isinstance(value, dict):
        out += b"d" + _U32.pack(len(value))
        for key, item in value.items():
            if not isinstance(key, str):
                raise StateFormatError(f"{where}: dict key {key!r} is not a str (it is a {type(key).__name__})")
            _encode(key, out, where, depth + 1)
            _encode(item, out, f"{where}[{key!r}]", depth + 1)
    else:
        _encode_numpy(value, out, where)


def _encode_int(value: int, out: bytearray, where: str) -> None:
    n = max(1, (value.bit_length() + 8) // 8)  # room for the sign bit
    if n > MAX_INT_BYTES:
        raise StateFormatError(f"{where}: integer of {value.bit_length()} bits is larger than {8 * MAX_INT_BYTES}")
    out += b"i" + bytes([n]) + value.to_bytes(n, "little", signed=True)


def _encode_numpy(value: Any, out: bytearray, where: str) -> None:
    """numpy scalars as the Python number they hold, arrays as raw data; anything else is not data."""
    module = type(value).__module__
    if module == "numpy":
        import numpy as np

        if isinstance(value, np.bool_):
            out += b"T" if bool(value) else b"F"
            return
        if isinstance(value, np.integer):
            _encode_int(int(value), out, where)
            return
        if isinstance(value, np.floating):
            out += b"f" + _F64.pack(float(value))
            return
        if isinstance(value, np.ndarray):
            dtype = value.dtype.newbyteorder("<").str if value.dtype.byteorder not in "|" else value.dtype.str
            code = _CODES.get(dtype)
            if code is None or value.ndim > 8:
                raise StateFormatError(f"{where}: a numpy array of dtype {value.dtype} and {value.ndim} "
                                       f"dimensions is not data this format holds ({', '.join(_CODES)})")
            out += b"a" + bytes([code, value.ndim]) + b"".join(_U32.pack(n) for n in value.shape)
            out += np.ascontiguousarray(value, dtype=np.dtype(dtype)).tobytes()
            return
    raise StateFormatError(f"{where}: a {type(value).__module__}.{type(value).__qualname__} is not data "
                           f"(a state holds None, bool, int, float, str, list, tuple, dict and numpy arrays)")


# --- decoding --------------------------------------------------------------------------------------------------
class _Reader:
    def __init__(self, data: bytes):
        self.data, self.pos = memoryview(data), 0

    def take(self, n: int, what: str) -> memoryview:
        if n < 0 or self.pos + n > len(self.data):
            raise StateFormatError(f"truncated state: {what} needs {n} bytes at offset {self.pos}, "
                                   f"{len(self.data) - self.pos} left")
        chunk = self.data[self.pos:self.pos + n]
        self.pos += n
        return chunk

    def u32(self, what: str) -> int:
        return _U32.unpack(self.take(4, what))[0]

    def count(self, what: str, item_bytes: int = 1) -> int:
        """A length field, no larger than the items the remaining bytes could hold."""
        n = self.u32(what)
        if n * item_bytes > len(self.data) - self.pos:
            raise StateFormatError(f"forged or truncated state: {what} claims {n} items at offset {self.pos - 4}, "
                                   f"only {len(self.data) - self.pos} bytes left")
        return n


def decode(data: bytes) -> Any:
    """The tree :func:`encode` wrote; :class:`StateFormatError` for anything else."""
    data = bytes(data)
    if data[:4] != MAGIC:
        raise StateFormatError(f"not a coopfmu state: it starts with {data[:4]!r}, not {MAGIC!r}")
    reader = _Reader(data)
    reader.pos = 4
    value = _decode(reader, 0)
    if reader.pos != len(data):
        raise StateFormatError(f"forged state: {len(data) - reader.pos} bytes after its end (offset {reader.pos})")
    return value


def _decode(r: _Reader, depth: int) -> Any:
    if depth > MAX_DEPTH:
        raise StateFormatError(f"forged state: nested deeper than {MAX_DEPTH} levels")
    offset = r.pos
    tag = bytes(r.take(1, "a record tag"))
    if tag == b"N":
        return None
    if tag in (b"T", b"F"):
        return tag == b"T"
    if tag == b"i":
        n = r.take(1, "an integer length")[0]
        if not 1 <= n <= MAX_INT_BYTES:
            raise StateFormatError(f"forged state: integer of {n} bytes at offset {offset}")
        return int.from_bytes(r.take(n, "an integer"), "little", signed=True)
    if tag == b"f":
        return _F64.unpack(r.take(8, "a float"))[0]
    if tag == b"s":
        n = r.count("a string length")
        try:
            return str(r.take(n, "a string"), "utf-8")
        except UnicodeDecodeError as exc:
            raise StateFormatError(f"forged state: string at offset {offset} is not UTF-8 ({exc})") from None
    if tag in (b"l", b"t"):
        items = [_decode(r, depth + 1) for _ in range(r.count("a list length"))]
        return items if tag == b"l" else tuple(items)
    if tag == b"d":
        out: dict[str, Any] = {}
        for _ in range(r.count("a dict length", 2)):
            key = _decode(r, depth + 1)
            if not isinstance(key, str):
                raise StateFormatError(f"forged state: dict key {key!r} near offset {offset} is not a str")
            out[key] = _decode(r, depth + 1)
        return out
    if tag == b"a":
        return _decode_array(r, offset)
    raise StateFormatError(f"forged state: unknown record tag {tag!r} at offset {offset}")


def _decode_array(r: _Reader, offset: int) -> Any:
    import numpy as np

    code, ndim = r.take(1, "an array dtype")[0], r.take(1, "an array rank")[0]
    if code not in _DTYPES or ndim > 8:
        raise StateFormatError(f"forged state: array of dtype code {code} and rank {ndim} at offset {offset}")
    shape = tuple(r.u32("an array dimension") for _ in range(ndim))
    dtype = np.dtype(_DTYPES[code])
    size = math.prod(shape) * dtype.itemsize
    return np.frombuffer(bytes(r.take(size, "array data")), dtype=dtype).reshape(shape).copy()


# --- structure -------------------------------------------------------------------------------------------------
def same_structure(expected: Any, got: Any, where: str = "state") -> str | None:
    """None when ``got`` has the shape of ``expected`` (types, dict keys, lengths, array dtypes and shapes; ints and
    floats are interchangeable; None matches anything, either way: a part a block holds only at times, such as a
    sampled block's clock before its first step or the outputs it holds between two sample instants); otherwise what
    differs first, e.g. ``state['block']: expected shape (6,), got (5,)``."""
    if expected is None or got is None:
        return None
    if isinstance(expected, dict):
        if not isinstance(got, dict):
            return f"{where}: expected a dict, got a {type(got).__name__}"
        if set(expected) != set(got):
            return f"{where}: expected the keys {sorted(expected)}, got {sorted(got)}"
        for key in expected:
            problem = same_structure(expected[key], got[key], f"{where}[{key!r}]")
            if problem:
                return problem
        return None
    if isinstance(expected, (list, tuple)):
        if not isinstance(got, (list, tuple)) or len(got) != len(expected):
            size = len(got) if isinstance(got, (list, tuple)) else type(got).__name__
            return f"{where}: expected a sequence of {len(expected)} items, got {size}"
        for k, (a, b) in enumerate(zip(expected, got)):
            problem = same_structure(a, b, f"{where}[{k}]")
            if problem:
                return problem
        return None
    if _is_array(expected):
        if not _is_array(got) or got.shape != expected.shape or got.dtype != expected.dtype:
            what = f"{got.dtype} {got.shape}" if hasattr(got, "shape") else type(got).__name__
            return f"{where}: expected an array {expected.dtype} {expected.shape}, got {what}"
        return None
    return _same_scalar(expected, got, where)


def _is_array(value: Any) -> bool:
    return type(value).__module__ == "numpy" and type(value).__name__ == "ndarray"


def _same_scalar(expected: Any, got: Any, where: str) -> str | None:
    def kind(v: Any) -> str:
        if isinstance(v, bool) or type(v).__name__ == "bool_":
            return "bool"
        if isinstance(v, str):
            return "str"
        if isinstance(v, (int, float)) or type(v).__module__ == "numpy":
            return "number"
        return type(v).__name__

    if kind(expected) != kind(got):
        return f"{where}: expected a {kind(expected)}, got a {kind(got)}"
    return None
