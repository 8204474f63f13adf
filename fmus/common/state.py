"""FMU state serialisation: {"meta": JSON-able, "arrays": {name: ndarray}} as .npz bytes (no
pickle), read back bit-exactly. An array entry "<prefix>_<name>" may be an object with
`to_arrays()` (a checkpoint kept by copy on write): its arrays are stored in its place as
"<prefix>_<part>" (the plant's "core_history" as "core_times" and "core_coefficients")."""

from __future__ import annotations

import io
import json
from typing import Any

import numpy as np


class FmuStateError(ValueError):
    """A serialized FMU state cannot be read back."""


def state_to_bytes(state: dict[str, Any]) -> bytes:
    """Serialize {"meta": JSON-able, "arrays": {name: ndarray}} losslessly (npz, no pickle)."""
    buf = io.BytesIO()
    arrays: dict[str, Any] = {}
    for key, value in state.get("arrays", {}).items():
        # A copy-on-write checkpoint (e.g. the plant's history) gives its rows as arrays here.
        parts = value.to_arrays() if hasattr(value, "to_arrays") else None
        if parts is None:
            arrays[f"a_{key}"] = np.asarray(value)
        else:
            prefix = key.rpartition("_")[0]
            arrays.update({f"a_{prefix}_{name}": np.asarray(v) for name, v in parts.items()})
    arrays["__meta__"] = np.frombuffer(json.dumps(state.get("meta", {})).encode("utf-8"), np.uint8)
    np.savez(buf, **arrays)
    return buf.getvalue()


def state_from_bytes(data: bytes) -> dict[str, Any]:
    """Inverse of state_to_bytes; raises FmuStateError on anything it cannot read.

    The bytes come from the host and may be anything: every failure of the readers (zipfile's
    BadZipFile and NotImplementedError, numpy's ValueError, json's, …) is that error.
    """
    try:
        with np.load(io.BytesIO(bytes(data)), allow_pickle=False) as npz:
            meta = json.loads(npz["__meta__"].tobytes().decode("utf-8"))
            arrays = {k[2:]: npz[k] for k in npz.files if k.startswith("a_")}
    except Exception as exc:
        raise FmuStateError(
            f"the serialized FMU state is unreadable: {type(exc).__name__}: {exc}"
        ) from exc
    if not isinstance(meta, dict):
        raise FmuStateError(
            f"the serialized FMU state is unreadable: its metadata is a {type(meta).__name__}, "
            "not a JSON object"
        )
    return {"meta": meta, "arrays": arrays}
