"""Assembly of a sweep's labelled ``xarray.Dataset`` from its point records.

The table of output variables (:data:`OUTPUT_VARS`) lives here; dims, coordinates and attrs are
described in ``docs/sweeps.md`` (Results).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import xarray as xr
from pydantic import BaseModel

from paddlebot._version import VERSION_STAMP
from paddlebot.simulation import tip_touches_body
from paddlebot.studies.spec import MODELS, SweepSpec, canonical_json

__all__ = ["OUTPUT_VARS", "assemble"]

#: Output variables: name in the Dataset -> (key in SteadyState.as_dict(), units, long name, kind)
OUTPUT_VARS: dict[str, tuple[str, str, str, str]] = {
    "mean_speed": ("mean_speed_m_s", "m/s", "mean swimming speed along the forward axis", "float"),
    "mean_speed_error": ("mean_speed_error_m_s", "m/s", "estimated error of the mean speed (NaN: not estimated)",
                         "float"),
    "tip_swing_deg": ("tip_swing_deg", "deg", "tip angle swing over a period", "float"),
    "tip_angle_min_deg": ("tip_angle_min_deg", "deg", "minimum tip tangent angle", "float"),
    "tip_angle_max_deg": ("tip_angle_max_deg", "deg", "maximum tip tangent angle", "float"),
    "disk_angle_min_deg": ("disk_angle_min_deg", "deg", "minimum disk angle", "float"),
    "disk_angle_max_deg": ("disk_angle_max_deg", "deg", "maximum disk angle", "float"),
    "residual": ("residual", "1", "periodic-orbit residual reported by the solver", "float"),
    "speed_change": ("speed_change", "1", "cycle-to-cycle mean speed change reported by the solver", "float"),
    "displacement_per_cycle": ("displacement_per_cycle_m", "m", "net forward displacement per drive period", "float"),
    "periods": ("periods", "1", "periods integrated (-1: not available)", "int"),
    "segments": ("segments", "1", "cilium segments of the finest resolution solved (-1: not available)", "int"),
    "steps_per_stroke": ("steps_per_stroke", "1", "time steps per stroke of the finest resolution solved "
                         "(-1: not available)", "int"),
    "method": ("method", "", "steady-state method (shooting/march)", "str"),
}


def _param_meta(dotted: str) -> dict[str, str]:
    """Coordinate attrs of a dotted parameter: its description and unit from the models."""
    top, *rest = dotted.split(".")
    model: Any = MODELS.get(top)
    info = None
    for part in rest:
        if not (isinstance(model, type) and issubclass(model, BaseModel)) or part not in model.model_fields:
            return {}
        info = model.model_fields[part]
        model = info.annotation
    if info is None:
        return {}
    extra = info.json_schema_extra if isinstance(info.json_schema_extra, dict) else {}
    meta = {"long_name": info.description or dotted}
    if "unit" in extra:
        meta["units"] = str(extra["unit"]) or "1"
    return meta


def assemble(spec: SweepSpec, records: Mapping[int, dict[str, Any]], created: str) -> xr.Dataset:
    """The sweep's dataset from its point records by index (points without a record: 'missing');
    ``created`` (UTC ISO time) is the store's creation time."""
    n, shape, dims = spec.n_points, spec.shape, spec.dims
    arrays: dict[str, np.ndarray] = {}
    for name, (_, _, _, kind) in OUTPUT_VARS.items():
        if kind == "float":
            arrays[name] = np.full(n, np.nan)
        elif kind == "int":
            arrays[name] = np.full(n, -1, dtype=np.int64)
        else:
            arrays[name] = np.full(n, "", dtype=object)
    status = np.full(n, "missing", dtype=object)
    error = np.full(n, "", dtype=object)
    warns = np.full(n, "", dtype=object)
    ctime = np.full(n, np.nan)
    for i, rec in records.items():
        status[i] = rec["status"]
        error[i] = rec.get("error", "")
        warns[i] = rec.get("warnings", "")
        ctime[i] = rec.get("compute_time_s", np.nan)
        res = rec.get("result") or {}
        for name, (key, _, _, kind) in OUTPUT_VARS.items():
            v = res.get(key)
            if v is None:
                continue
            if kind == "float":
                arrays[name][i] = float(v)
            elif kind == "int":
                arrays[name][i] = int(v)
            else:
                arrays[name][i] = str(v)
    data_vars = {}
    for name, (_, units, long_name, _) in OUTPUT_VARS.items():
        attrs = {"long_name": long_name}
        if units:
            attrs["units"] = units
        data_vars[name] = (dims, arrays[name].reshape(shape), attrs)
    # an 'ok' point whose stroke would push the cilium through the body: computed, but not physical
    contact = np.array([status[i] == "ok" and tip_touches_body(arrays["tip_angle_min_deg"][i], arrays["tip_angle_max_deg"][i])
                        for i in range(n)], dtype=bool)
    data_vars["tip_contact"] = (dims, contact.reshape(shape), {
        "long_name": "the cilium tip leaves (0, 180) deg, so it would touch the body: contact is not modelled, the "
                     "point's numbers are not physical"})
    data_vars["status"] = (dims, status.reshape(shape), {"long_name": "point status: ok, failed or missing"})
    data_vars["error"] = (dims, error.reshape(shape), {"long_name": "error message of a failed point"})
    data_vars["warnings"] = (dims, warns.reshape(shape), {"long_name": "warnings raised by the point function"})
    data_vars["compute_time_s"] = (dims, ctime.reshape(shape), {"units": "s", "long_name": "wall time of the point function"})
    if spec.mode == "grid":
        coords = {name: (name, np.asarray(vals), _param_meta(name)) for name, vals in spec.axes.items()}
    else:
        coords = {"point": ("point", np.arange(n), {"long_name": "point index"})}
        coords.update({name: ("point", np.asarray(vals), _param_meta(name)) for name, vals in spec.axes.items()})
    n_ok = int(sum(s == "ok" for s in status))
    n_failed = int(sum(s == "failed" for s in status))
    attrs = {
        "title": f"paddlebot sweep {spec.name}",
        "sweep_name": spec.name,
        "sweep_mode": spec.mode,
        "sweep_config": canonical_json(spec.config_dict()),
        "config_hash": spec.config_hash(),
        "paddlebot_version": VERSION_STAMP,
        "created": created,
        "n_points": n,
        "n_ok": n_ok,
        "n_failed": n_failed,
        "n_tip_contact": int(contact.sum()),
        "n_missing": n - n_ok - n_failed,
    }
    if spec.description:
        attrs["description"] = spec.description
    return xr.Dataset(data_vars, coords=coords, attrs=attrs)
