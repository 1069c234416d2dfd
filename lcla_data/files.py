"""Reading an artefact's files before trusting them: JSON with a one-line error naming the file, and
safetensors files checked whole against their own header (a copy cut short is refused, not half loaded).

No torch, no safetensors library: a check runs before any heavy import. A safetensors file is an 8-byte
little-endian header length, a JSON header (``{name: {"dtype", "shape", "data_offsets": [begin, end]}}``
plus an optional ``__metadata__``) and the tensors' bytes, which the offsets must cover exactly
(https://huggingface.co/docs/safetensors: the format; the library refuses the same files, with a traceback).
"""

from __future__ import annotations

import json
import math
import struct
from pathlib import Path
from typing import Any

# Bytes per element of each safetensors dtype; a dtype not listed (sub-byte ones) skips the per-tensor size check.
DTYPE_BYTES = {
    "BOOL": 1,
    "U8": 1,
    "I8": 1,
    "F8_E5M2": 1,
    "F8_E4M3": 1,
    "F8_E8M0": 1,
    "I16": 2,
    "U16": 2,
    "F16": 2,
    "BF16": 2,
    "I32": 4,
    "U32": 4,
    "F32": 4,
    "I64": 8,
    "U64": 8,
    "F64": 8,
    "C64": 8,
    "C128": 16,
}
MAX_HEADER_BYTES = 100_000_000  # the safetensors library's own limit on the JSON header


def read_json(path: str | Path, what: str, error: type[ValueError] = ValueError) -> Any:
    """``path`` as JSON, or a one-line error naming the file and what was expected: ``FileNotFoundError`` when it
    is missing, ``error`` (a ``ValueError`` subclass: ``DatasetError``, ``ExpertCheckpointError``, ...) when it is
    not valid JSON. The one JSON reader for artefacts a user hands over; a caller with its own missing-file
    message checks ``is_file()`` first."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: missing; expected the {what}")
    try:
        return json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise error(f"{path}: not valid JSON ({exc}); expected the {what}") from exc


def check_safetensors(path: Path) -> dict[str, dict[str, Any]]:
    """The tensor entries of the safetensors file ``path`` (name -> dtype, shape, data_offsets) once the file is
    checked whole: its size is 8 + header + the end of the last tensor, the tensors tile the data without gaps
    and each spans its dtype x shape. Raises a one-line ``ValueError`` naming the file otherwise."""
    if not path.is_file():
        raise FileNotFoundError(f"{path}: missing; expected safetensors weights")
    size = path.stat().st_size
    with path.open("rb") as f:
        head = f.read(8)
        if len(head) < 8:
            raise ValueError(
                f"{path}: {size} bytes; expected a safetensors file (8-byte header length, header, tensors)"
            )
        (length,) = struct.unpack("<Q", head)
        if length > MAX_HEADER_BYTES or 8 + length > size:
            raise ValueError(
                f"{path}: truncated or not safetensors: {size} bytes, its first 8 bytes announce a "
                f"{length}-byte header; expected a complete safetensors file (copy or save it again)"
            )
        raw = f.read(length)
    try:
        header = json.loads(raw)
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(
            f"{path}: the safetensors header is not valid JSON ({exc}); expected a safetensors file"
        ) from exc
    if not isinstance(header, dict):
        raise ValueError(f"{path}: the safetensors header is a {type(header).__name__}; expected a JSON object")
    tensors = {k: v for k, v in header.items() if k != "__metadata__"}
    spans = []
    for name, entry in tensors.items():
        try:
            dtype, shape, (begin, end) = entry["dtype"], [int(d) for d in entry["shape"]], entry["data_offsets"]
            begin, end = int(begin), int(end)
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(
                f"{path}: tensor {name!r}: header entry {entry!r}; expected dtype, shape and data_offsets [begin, end]"
            ) from exc
        needed = math.prod(shape) * DTYPE_BYTES[dtype] if dtype in DTYPE_BYTES else None
        if begin < 0 or end < begin or (needed is not None and end - begin != needed):
            raise ValueError(
                f"{path}: tensor {name!r} spans bytes [{begin}, {end}), its {dtype} shape {shape} "
                f"needs {needed}; expected a safetensors file whose header fits its tensors"
            )
        spans.append((begin, end, name))
    position = 0
    for begin, end, name in sorted(spans):
        if begin != position:
            raise ValueError(
                f"{path}: tensor {name!r} starts at data byte {begin}, the tensors before it end at "
                f"{position}; expected tensors that tile the data without gaps or overlaps"
            )
        position = end
    data = size - 8 - length
    if position != data:
        found = "truncated" if position > data else f"{data - position} bytes after the last tensor"
        raise ValueError(
            f"{path}: {found}: {size} bytes, its header describes {8 + length + position}; expected "
            "a complete safetensors file (copy or save it again)"
        )
    return tensors


def safetensors_parameters(path: Path) -> int:
    """Number of parameters (elements) in the safetensors file ``path``, once ``check_safetensors`` passed it."""
    return sum(math.prod(int(d) for d in entry["shape"]) for entry in check_safetensors(path).values())
