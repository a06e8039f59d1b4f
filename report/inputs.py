"""The figures a report needs, packed into one blob by the job and unpacked
when the report is first requested (the job no longer renders HTML; see
docs/result_schema.md, "Report").

The pack is a NumPy ``.npz`` (no pickle): member ``tree`` holds the
PipelineResult as JSON in which arrays are references ``{"__nd__": "aK"}``
to the members ``aK``, mrcal camera models are their fields at full
precision (optimization inputs included) and calib's dataclasses are tagged with
their type. Anything else raises TypeError: the caller then renders the
report at once instead.
"""
from __future__ import annotations

import dataclasses
import importlib
import io
import json
from typing import Any

import numpy as np

from calib.pipeline import PipelineResult

FORMAT_VERSION = 1


def pack_report_inputs(result: PipelineResult) -> bytes:
    """``result`` as ``.npz`` bytes. TypeError for a value it cannot hold."""
    arrays: dict[str, np.ndarray] = {}
    tree = {"format": FORMAT_VERSION, "document": _enc(result.document, arrays),
            "cameras": _enc(result.cameras, arrays), "observations": _enc(result.observations, arrays),
            "extras": _enc(result.extras, arrays)}
    buf = io.BytesIO()
    np.savez(buf, tree=np.frombuffer(json.dumps(tree, allow_nan=True).encode(), dtype=np.uint8), **arrays)
    return buf.getvalue()


def unpack_report_inputs(data: bytes) -> PipelineResult:
    """The PipelineResult :func:`pack_report_inputs` packed (models are
    rebuilt from their fields). ValueError for a pack of another format."""
    with np.load(io.BytesIO(data), allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    tree = json.loads(arrays.pop("tree").tobytes().decode())
    if tree.get("format") != FORMAT_VERSION:
        raise ValueError(f"report inputs of format {tree.get('format')!r}, expected {FORMAT_VERSION}")
    return PipelineResult(document=_dec(tree["document"], arrays), cameras=_dec(tree["cameras"], arrays),
                          observations=_dec(tree["observations"], arrays), extras=_dec(tree["extras"], arrays))


def _enc(v: Any, arrays: dict[str, np.ndarray]) -> Any:
    if v is None or isinstance(v, (bool, int, float, str)):
        return v
    if isinstance(v, np.ndarray):
        if v.dtype == object:
            raise TypeError("object arrays are not packed")
        key = f"a{len(arrays)}"
        arrays[key] = v
        return {"__nd__": key}
    if isinstance(v, np.generic):
        return _enc(v.item(), arrays)
    if isinstance(v, dict):
        if all(isinstance(k, str) for k in v):
            return {"__dict__": {k: _enc(x, arrays) for k, x in v.items()}}
        return {"__items__": [[_enc(k, arrays), _enc(x, arrays)] for k, x in v.items()]}
    if isinstance(v, list):
        return [_enc(x, arrays) for x in v]
    if isinstance(v, tuple):
        return {"__tuple__": [_enc(x, arrays) for x in v]}
    if isinstance(v, slice):
        return {"__slice__": [_enc(v.start, arrays), _enc(v.stop, arrays), _enc(v.step, arrays)]}
    name = type(v).__name__
    if dataclasses.is_dataclass(v) and type(v).__module__.split(".")[0] == "calib":  # our plain data only
        return {"__dc__": f"{type(v).__module__}:{type(v).__qualname__}",
                "fields": {f.name: _enc(getattr(v, f.name), arrays) for f in dataclasses.fields(v) if f.init}}
    if name == "cameramodel" and type(v).__module__.startswith("mrcal"):
        return {"__cameramodel__": _enc(_model_fields(v), arrays)}
    raise TypeError(f"cannot pack a {type(v).__module__}.{name} for the report")


def _dataclass(ref: str) -> Any:
    """The calib dataclass named ``module:qualname`` (nothing else is loaded)."""
    module, _, qualname = ref.partition(":")
    if module.split(".")[0] != "calib":
        raise ValueError(f"not a calib dataclass: {ref!r}")
    cls: Any = importlib.import_module(module)
    for part in qualname.split("."):
        cls = getattr(cls, part)
    if not (isinstance(cls, type) and dataclasses.is_dataclass(cls)):
        raise ValueError(f"not a dataclass: {ref!r}")
    return cls


def _model_fields(m: Any) -> dict[str, Any]:
    """What a mrcal.cameramodel holds, at full precision (its text form
    rounds the intrinsics)."""
    oi = m.optimization_inputs()
    return {"intrinsics": m.intrinsics(), "imagersize": m.imagersize(), "rt_cam_ref": m.rt_cam_ref(),
            "valid_intrinsics_region": m.valid_intrinsics_region(), "optimization_inputs": oi,
            "icam_intrinsics": m.icam_intrinsics() if oi is not None else None}


def _dec(v: Any, arrays: dict[str, np.ndarray]) -> Any:
    if isinstance(v, list):
        return [_dec(x, arrays) for x in v]
    if not isinstance(v, dict):
        return v
    if "__nd__" in v:
        return arrays[v["__nd__"]]
    if "__dict__" in v:
        return {k: _dec(x, arrays) for k, x in v["__dict__"].items()}
    if "__items__" in v:
        return {_dec(k, arrays): _dec(x, arrays) for k, x in v["__items__"]}
    if "__tuple__" in v:
        return tuple(_dec(x, arrays) for x in v["__tuple__"])
    if "__slice__" in v:
        return slice(*(_dec(x, arrays) for x in v["__slice__"]))
    if "__dc__" in v:
        return _dataclass(v["__dc__"])(**{k: _dec(x, arrays) for k, x in v["fields"].items()})
    if "__cameramodel__" in v:
        import mrcal

        f = _dec(v["__cameramodel__"], arrays)
        m = mrcal.cameramodel(intrinsics=f["intrinsics"], imagersize=f["imagersize"], rt_cam_ref=f["rt_cam_ref"],
                              valid_intrinsics_region=f["valid_intrinsics_region"])
        if f["optimization_inputs"] is not None:
            m.intrinsics(f["intrinsics"], imagersize=f["imagersize"], optimization_inputs=f["optimization_inputs"],
                         icam_intrinsics=f["icam_intrinsics"])
        return m
    raise ValueError(f"unknown packed value {sorted(v)}")
