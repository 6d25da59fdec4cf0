"""Save / load a reduced model: one netCDF-4 file of plain arrays + JSON metadata (no pickle).

Global attributes: ``kind`` = "rom", ``schema`` = "porosurrogate.rom", ``schema_version`` = 1,
``fom_source_sha256`` (the FOM source the model was trained with, which its kernels are),
``mesh_level``, ``meta_json`` (training settings, sizes, material) and ``content_sha256``
(SHA-256 of every array and of ``meta_json``: an edited or truncated file is refused).
Each array is a variable with its own dimensions ``<name>_d<k>``.  A model of local bases
(``ClusteredReducedModel``) has ``n_clusters`` = C > 0: its root holds the cluster layout in
``meta_json`` and no arrays, member c is group ``cluster_<c>`` with that model's arrays,
``meta_json`` and ``content_sha256``, and the root's ``content_sha256`` covers the layout and
the members' digests.
"""

from __future__ import annotations

import hashlib
import json

import numpy as np

from ..fileschema import check_schema
from ..params import ParameterError

SCHEMA = "porosurrogate.rom"
SCHEMA_VERSION = 1
REQUIRED = ("V", "train_q", "train_kappa", "train_width", "train_speed", "param_lo", "param_hi",
            "indicator_dofs", "s_cell_weight", "s_film_weight", "s_contact_weight", "sv_u", "sv_p")


def _digest(arrays: dict, meta_json: str) -> str:
    h = hashlib.sha256()
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        h.update(name.encode() + b"\0" + str(a.dtype.str).encode() + str(a.shape).encode())
        h.update(a.tobytes())
    h.update(meta_json.encode())
    return h.hexdigest()


def _stored(a) -> np.ndarray:
    a = np.asarray(a)
    if a.dtype == bool:
        a = a.astype(np.int8)
    if a.dtype.kind == "i":
        a = a.astype(np.int64)
    elif a.dtype.kind != "f":
        a = a.astype(np.float64)
    return np.ascontiguousarray(a)


def _layout_digest(member_digests: list, meta_json: str) -> str:
    """The root digest of a clustered model: its layout's ``meta_json`` and the members' digests in order."""
    return _digest({f"cluster_{c}": np.frombuffer(d.encode(), np.uint8) for c, d in enumerate(member_digests)},
                   meta_json)


def _write_arrays(group, arrays: dict) -> None:
    for name, a in arrays.items():
        dims = []
        for k, n in enumerate(a.shape):
            d = f"{name}_d{k}"
            group.createDimension(d, n)
            dims.append(d)
        v = group.createVariable(name, a.dtype, tuple(dims), zlib=True, complevel=1)
        v[...] = a


def _model_content(model) -> tuple:
    """(arrays to store, meta_json, digest) of one ReducedModel."""
    arrays = {k: _stored(v) for k, v in model.arrays.items() if k != "Vp_vertices"}
    meta_json = json.dumps(model.meta, sort_keys=True, default=float)
    return arrays, meta_json, _digest(arrays, meta_json)


def save_rom(model, path: str) -> None:
    """Write ``model`` (a ReducedModel, or a ClusteredReducedModel: its layout in the root's
    ``meta_json``, member c in group ``cluster_<c>`` with its own ``meta_json`` and
    ``content_sha256``) to ``path`` (temporary file, then rename)."""
    import netCDF4

    from ..commands.common import atomic_write

    members = getattr(model, "members", None)
    if members is None:
        arrays, meta_json, digest = _model_content(model)
        parts = []
    else:
        arrays, meta_json = {}, json.dumps(model.meta, sort_keys=True, default=float)
        parts = [_model_content(m) for m in members]
        digest = _layout_digest([p[2] for p in parts], meta_json)

    def write(tmp):
        with netCDF4.Dataset(tmp, "w", format="NETCDF4") as nc:
            nc.setncatts({"kind": model.kind, "schema": SCHEMA, "schema_version": np.int32(SCHEMA_VERSION),
                          "fom_source_sha256": model.meta["fom_source_sha256"],
                          "mesh_level": model.meta["mesh_level"], "meta_json": meta_json,
                          "content_sha256": digest, "n_clusters": np.int32(len(parts)),
                          "title": "porosurrogate POD-Galerkin reduced model of the bearing (ECSW)"
                          + (f", {len(parts)} local models" if parts else "")})
            _write_arrays(nc, arrays)
            for c, (a, mj, dg) in enumerate(parts):
                g = nc.createGroup(f"cluster_{c}")
                g.setncatts({"meta_json": mj, "content_sha256": dg})
                _write_arrays(g, a)

    atomic_write(path, write)


def _checked_model(path: str, where: str, arrays: dict, attrs: dict):
    """A ReducedModel from one group's arrays and attributes, or a one-line ParameterError."""
    from .model import ReducedModel

    missing = [n for n in REQUIRED if n not in arrays]
    if missing or "meta_json" not in attrs or "content_sha256" not in attrs:
        raise ParameterError(f"{path}{where} lacks {', '.join(missing) or 'its metadata'}: not a complete reduced model")
    meta_json = str(attrs["meta_json"])
    if _digest(arrays, meta_json) != attrs["content_sha256"]:
        raise ParameterError(f"{path}{where}: the content does not match its content_sha256 (edited or corrupt file)")
    meta = _meta(path, meta_json)
    n, r = arrays["V"].shape
    if n != meta.get("n_dofs") or r != meta.get("r_u", -1) + meta.get("r_p", -1):
        raise ParameterError(f"{path}{where}: basis shape {arrays['V'].shape} disagrees with its metadata")
    return ReducedModel(meta, arrays)


def _meta(path: str, meta_json: str) -> dict:
    try:
        return json.loads(meta_json)
    except ValueError:
        raise ParameterError(f"{path}: meta_json is not valid JSON") from None


def load_rom(path: str, check_fom: bool = True):
    """Read a reduced model written by ``save_rom`` (single or clustered).  A missing,
    foreign, edited or truncated file, or one trained with another FOM version, raises
    ``ParameterError`` (one line)."""
    import os

    from ..params import MESH_LEVELS
    from ..snapshots.store import fom_source_fingerprint
    from .model import KIND

    if not os.path.isfile(path):
        raise ParameterError(f"reduced model {path!r} does not exist")
    try:
        import netCDF4

        with netCDF4.Dataset(path, "r") as nc:
            attrs = {k: nc.getncattr(k) for k in nc.ncattrs()}
            check_schema(path, attrs, SCHEMA, SCHEMA_VERSION, "reduced model")
            if attrs.get("kind") != KIND:
                raise ParameterError(f"{path} is not a porosurrogate reduced model: kind = {attrs.get('kind')!r} "
                                     f"(expected {KIND!r})")
            nc.set_auto_mask(False)
            arrays = {name: np.array(v[...]) for name, v in nc.variables.items()}
            groups = {name: ({k: g.getncattr(k) for k in g.ncattrs()},
                             {n: np.array(v[...]) for n, v in g.variables.items()}) for name, g in nc.groups.items()}
    except ParameterError:
        raise
    except Exception as exc:
        raise ParameterError(f"{path} is not a readable netCDF file ({type(exc).__name__})") from None
    n_clusters = int(attrs.get("n_clusters", 0))
    if n_clusters:
        if "meta_json" not in attrs or "content_sha256" not in attrs:
            raise ParameterError(f"{path} lacks its metadata: not a complete reduced model")
        names = [f"cluster_{c}" for c in range(n_clusters)]
        absent = [n for n in names if n not in groups]
        if absent:
            raise ParameterError(f"{path} lacks the groups {', '.join(absent)} of its {n_clusters} local models")
        meta_json = str(attrs["meta_json"])
        if _layout_digest([str(groups[n][0].get("content_sha256", "")) for n in names],
                          meta_json) != attrs["content_sha256"]:
            raise ParameterError(f"{path}: the content does not match its content_sha256 (edited or corrupt file)")
        meta = _meta(path, meta_json)
        members = [_checked_model(path, f" (group {n})", groups[n][1], groups[n][0]) for n in names]
    else:
        model = _checked_model(path, "", arrays, attrs)
        meta = model.meta
    cur = fom_source_fingerprint()
    if check_fom and meta.get("fom_source_sha256") != cur:
        raise ParameterError(f"{path} was trained with another FOM version (fom_source_sha256 "
                             f"{str(meta.get('fom_source_sha256'))[:12]}..., this code {cur[:12]}...): retrain it")
    if meta.get("mesh_level") not in MESH_LEVELS or attrs.get("mesh_level") != meta.get("mesh_level"):
        raise ParameterError(f"{path} records mesh level {attrs.get('mesh_level')!r}: allowed {', '.join(MESH_LEVELS)}")
    if not n_clusters:
        return model
    from .clustered import ClusteredReducedModel

    if any(m.meta.get("fom_source_sha256") != meta.get("fom_source_sha256") for m in members):
        raise ParameterError(f"{path}: its local models record different FOM versions (inconsistent file)")
    return ClusteredReducedModel(meta, members)
