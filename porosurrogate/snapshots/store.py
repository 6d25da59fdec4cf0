"""Run folders (one file per finished sample) and the campaign dataset (netCDF schema 1).

Run folder
----------
``campaign.json``            the design points, the model spec, options, the chains
``samples/sample-NNNNNN.npz``  one per finished sample (status ok or failed), written to a
                             temporary name in the same folder and renamed, so a file is
                             either complete or absent.  Arrays only (``np.load`` with
                             ``allow_pickle=False``): status, message, qoi_names,
                             qoi_values, newton_iterations, wall_time, seeded_from, x and,
                             with fields, u and p.

Dataset (``SCHEMA`` / ``SCHEMA_VERSION``; documented in datasets/README.md)
------------------------------------------------------------------------------
Dimension ``sample``; coordinates kappa [m2], width [m], speed [rad/s], interference
[m]; one variable per QoI; ``status`` (0 ok, 1 failed, 2 not run), ``message``,
``newton_iterations``, ``wall_time`` [s], ``chain``, ``seeded_from``; optionally the
fields ``u`` (sample, node, component) [m] and ``p`` (sample, vertex) [Pa] with the
reference mesh stored once (``mesh_nodes`` (node, component), ``mesh_cells`` (cell,
cell_node) P2 tetrahedra in scikit-fem node order; the first ``vertex`` nodes are the
mesh vertices).  Every variable has ``units`` and ``long_name``.
"""

from __future__ import annotations

import datetime
import hashlib
import json
import os
import re
import tempfile

import numpy as np

from ..fileschema import check_schema
from ..params import ParameterError

SCHEMA = "porosurrogate.snapshots"
SCHEMA_VERSION = 1
STATUS_CODES = {"ok": 0, "failed": 1, "not_run": 2}
CAMPAIGN_FILE = "campaign.json"
SAMPLES_DIR = "samples"
_SAMPLE_RE = re.compile(r"^sample-(\d{6,})\.npz$")


def _umask_mode(path: str) -> None:
    """Give a file written through a temporary name the usual permissions (0666 & ~umask)."""
    mask = os.umask(0)
    os.umask(mask)
    os.chmod(path, 0o666 & ~mask)


def mesh_fingerprint(mesh: dict) -> str:
    """SHA-256 of a reference mesh (node coordinates and cells): samples of one campaign must share it."""
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(mesh["nodes"], dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(mesh["cells"], dtype=np.int64).tobytes())
    h.update(str(int(mesh["n_vertices"])).encode())
    return h.hexdigest()


def fom_source_fingerprint() -> str:
    """SHA-256 of the full-order model's source (``porosurrogate/fom/*.py`` and ``params.py``).

    Recorded with the campaign and with every sample: samples computed by different
    revisions of the FOM are never combined into one dataset."""
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    h = hashlib.sha256()
    files = [os.path.join(root, "params.py")] + sorted(
        os.path.join(root, "fom", f) for f in os.listdir(os.path.join(root, "fom")) if f.endswith(".py"))
    for path in files:
        h.update(os.path.relpath(path, root).encode() + b"\0")
        with open(path, "rb") as fh:
            h.update(fh.read())
    return h.hexdigest()


# --------------------------------------------------------------------------- run folder
def sample_path(run_dir: str, index: int) -> str:
    return os.path.join(run_dir, SAMPLES_DIR, f"sample-{index:06d}.npz")


def write_sample(run_dir: str, index: int, record: dict) -> str:
    """Write one sample record atomically (temporary file in the same folder, fsync, rename)."""
    path = sample_path(run_dir, index)
    directory = os.path.dirname(path)
    os.makedirs(directory, exist_ok=True)
    arrays = {
        "index": np.int64(index),
        "status": np.str_(record["status"]),
        "message": np.str_(record.get("message", "")),
        "qoi_names": np.array(list(record.get("qoi", {})), dtype=str),
        "qoi_values": np.array(list(record.get("qoi", {}).values()), dtype=float),
        "newton_iterations": np.int64(record.get("newton_iterations", -1)),
        "wall_time": np.float64(record.get("wall_time", np.nan)),
        "seeded_from": np.int64(record.get("seeded_from", -1)),
        "fom_source": np.str_(record.get("fom_source", "")),
    }
    for key in ("x", "u", "p"):
        if record.get(key) is not None:
            arrays[key] = np.asarray(record[key], float)
    fd, tmp = tempfile.mkstemp(prefix=".tmp-sample-", suffix=".npz", dir=directory)
    try:
        with os.fdopen(fd, "wb") as fh:
            np.savez(fh, **arrays)
            fh.flush()
            os.fsync(fh.fileno())
        _umask_mode(tmp)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise
    return path


def read_sample(path: str) -> dict:
    """Read a sample record (no pickles).  Raises ValueError if the file is unreadable."""
    try:
        with np.load(path, allow_pickle=False) as z:
            rec = {
                "index": int(z["index"]), "status": str(z["status"]), "message": str(z["message"]),
                "qoi": dict(zip([str(s) for s in z["qoi_names"]], [float(v) for v in z["qoi_values"]], strict=True)),
                "newton_iterations": int(z["newton_iterations"]), "wall_time": float(z["wall_time"]),
                "seeded_from": int(z["seeded_from"]),
                "fom_source": str(z["fom_source"]) if "fom_source" in z.files else "",
            }
            for key in ("x", "u", "p"):
                rec[key] = z[key] if key in z.files else None
    except Exception as exc:  # zipfile.BadZipFile, KeyError, EOFError, ...
        raise ValueError(f"{path}: unreadable sample record ({type(exc).__name__}: {exc})") from None
    if rec["status"] not in ("ok", "failed"):
        raise ValueError(f"{path}: unknown status {rec['status']!r}")
    return rec


def finished_samples(run_dir: str) -> dict:
    """{index: path} of the sample files in a run folder (by name; not opened)."""
    d = os.path.join(run_dir, SAMPLES_DIR)
    out = {}
    if os.path.isdir(d):
        for name in os.listdir(d):
            m = _SAMPLE_RE.match(name)
            if m:
                out[int(m.group(1))] = os.path.join(d, name)
    return out


def clean_run_dir(run_dir: str) -> dict:
    """Remove temporary files left by a killed run and any unreadable sample file.

    Returns {"temporary": n, "corrupt": n} removed.  A complete sample file is never
    removed; an unreadable one can only come from outside tampering or a disk fault,
    and is recomputed."""
    removed = {"temporary": 0, "corrupt": 0}
    d = os.path.join(run_dir, SAMPLES_DIR)
    if not os.path.isdir(d):
        return removed
    for name in os.listdir(d):
        path = os.path.join(d, name)
        if name.startswith(".tmp-"):
            os.remove(path)
            removed["temporary"] += 1
        elif _SAMPLE_RE.match(name):
            try:
                read_sample(path)
            except ValueError:
                os.remove(path)
                removed["corrupt"] += 1
    for name in os.listdir(run_dir):
        if name.startswith(".tmp-"):
            os.remove(os.path.join(run_dir, name))
            removed["temporary"] += 1
    return removed


def write_campaign(run_dir: str, info: dict) -> None:
    from ..commands.common import write_json

    os.makedirs(run_dir, exist_ok=True)
    # not strict: a resume compares these options, far = inf included, with the new ones
    write_json(os.path.join(run_dir, CAMPAIGN_FILE), info, strict=False)


def read_campaign(run_dir: str) -> dict:
    path = os.path.join(run_dir, CAMPAIGN_FILE)
    try:
        with open(path) as fh:
            return json.load(fh)
    except OSError:
        raise ParameterError(f"run folder {run_dir!r} has no readable {CAMPAIGN_FILE}") from None
    except json.JSONDecodeError as exc:
        raise ParameterError(f"{path} is not valid JSON: {exc.msg} at line {exc.lineno}") from None


# --------------------------------------------------------------------------- dataset
def _var_attrs(units: str, long_name: str, **extra) -> dict:
    return {"units": units, "long_name": long_name, **extra}


def combine(run_dir: str, out: str | None = None, fields: bool | None = None):
    """Combine a run folder into one xarray Dataset (schema 1); write it to ``out`` if given.

    Samples without a record get status 2 (not run) and NaN QoIs.  ``fields=None``
    keeps the campaign's choice; ``False`` drops the fields.  Writing is atomic.
    """
    import xarray as xr

    from .. import __version__
    from .models import make_model, metadata_for

    info = read_campaign(run_dir)
    model = make_model(info["model"]["name"], **info["model"]["options"])
    d = info["design"]
    n = len(d["kappa"])
    want_fields = bool(info["fields"]) if fields is None else bool(fields) and bool(info["fields"])
    files = finished_samples(run_dir)
    records = {}
    for i, path in files.items():
        if i < n:
            records[i] = read_sample(path)
    expected_source = info.get("fom_source_sha256")
    if expected_source:
        other = sorted(i for i, r in records.items() if r["fom_source"] != expected_source)
        if other:
            raise ParameterError(
                f"samples {', '.join(map(str, other[:10]))}{' ...' if len(other) > 10 else ''} in {run_dir!r} were "
                f"computed by another revision of the FOM source than the campaign: not combined")
    names = []
    for rec in records.values():
        for k in rec["qoi"]:
            if k not in names:
                names.append(k)
    table = model.qoi_metadata()
    for k in table:
        if k not in names and all(r["status"] == "failed" for r in records.values()):
            names.append(k)  # keep the variables even when nothing converged
    meta = {}
    undeclared = []
    for k in names:
        try:
            meta[k] = metadata_for(k, table)
        except KeyError:
            undeclared.append(k)
    if undeclared:
        raise ParameterError(
            f"QoIs without units in model {model.name!r}: {', '.join(undeclared)}; declare them in "
            f"porosurrogate/snapshots/models.py and run the combine again (the run folder is kept)")

    status = np.full(n, STATUS_CODES["not_run"], np.int8)
    message = np.array(["not run"] * n, dtype=object)
    iters = np.full(n, -1, np.int32)
    wall = np.full(n, np.nan)
    seeded = np.full(n, -1, np.int32)
    q = {k: np.full(n, np.nan) for k in names}
    chain_of = np.full(n, -1, np.int32)
    for c, ch in enumerate(info["chains"]):
        chain_of[np.asarray(ch, int)] = c
    for i, rec in records.items():
        status[i] = STATUS_CODES[rec["status"]]
        message[i] = rec["message"]
        iters[i] = rec["newton_iterations"]
        wall[i] = rec["wall_time"]
        seeded[i] = rec["seeded_from"]
        for k, v in rec["qoi"].items():
            q[k][i] = v
    S = ("sample",)
    coords = {
        "sample": ("sample", np.arange(n, dtype=np.int32), _var_attrs("1", "sample index in the design")),
        "kappa": (S, np.asarray(d["kappa"]), _var_attrs("m2", "intrinsic permeability")),
        "width": (S, np.asarray(d["width"]), _var_attrs("m", "full bearing width")),
        "speed": (S, np.asarray(d["speed"]), _var_attrs("rad/s", "rotation speed")),
        "interference": (S, np.full(n, float(d["interference"])), _var_attrs("m", "interference of the wall")),
    }
    data = {k: (S, q[k], _var_attrs(*meta[k])) for k in names}
    data.update(
        status=(S, status, _var_attrs("1", "solve status", flag_values=np.array([0, 1, 2], np.int8),
                                      flag_meanings="ok failed not_run")),
        message=(S, message.astype(str), _var_attrs("1", "failure message (empty when ok)")),
        newton_iterations=(S, iters, _var_attrs("1", "Newton iterations of the solve (-1: not run)")),
        wall_time=(S, wall, _var_attrs("s", "wall-clock time of the solve")),
        chain=(S, chain_of, _var_attrs("1", "continuation chain the sample was solved in")),
        seeded_from=(S, seeded, _var_attrs("1", "sample whose state seeded this solve (-1: none)")),
    )
    attrs = {
        "schema": SCHEMA, "schema_version": np.int32(SCHEMA_VERSION), "package_version": __version__,
        "created": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "design_kind": d["kind"], "design_seed": "none" if d["seed"] is None else str(d["seed"]),
        "design_skip": np.int32(d.get("skip", 0)),
        "fields": np.int32(want_fields), "Conventions": "CF-1.8",
        "fom_source_sha256": expected_source or "unrecorded",
        "mesh_sha256": info.get("mesh_fingerprint") or "unrecorded",
        "title": f"porosurrogate snapshot campaign ({model.name})",
    }
    for name, (lo, hi) in d["bounds"].items():
        attrs[f"bounds_{name}"] = np.array([lo, hi])
    for k, v in model.attrs().items():
        attrs[k] = np.int32(v) if isinstance(v, (bool, np.bool_)) else v
    if want_fields or info.get("mesh_fingerprint"):
        mesh = model.reference_mesh()
        if info.get("mesh_fingerprint") and info["mesh_fingerprint"] != mesh_fingerprint(mesh):
            raise ParameterError(
                f"the reference mesh of model {model.name!r} (level {model.mesh!r}) has changed since the campaign in "
                f"{run_dir!r} started: its samples belong to another mesh; start a new run folder")
    if want_fields:
        nodes, cells, nv = mesh["nodes"], mesh["cells"], int(mesh["n_vertices"])
        u = np.full((n, nodes.shape[0], 3), np.nan)
        p = np.full((n, nv), np.nan)
        for i, rec in records.items():
            if rec["status"] == "ok":
                if rec["u"] is None or rec["p"] is None:
                    raise ParameterError(f"sample {i} in {run_dir!r} has no fields: rerun without --fields")
                if rec["u"].shape != u.shape[1:] or rec["p"].shape != p.shape[1:]:
                    raise ParameterError(
                        f"sample {i} in {run_dir!r} has fields of shape {rec['u'].shape}, {rec['p'].shape}, the "
                        f"reference mesh needs {u.shape[1:]}, {p.shape[1:]}: the mesh changed during the campaign")
                u[i], p[i] = rec["u"], rec["p"]
        data.update(
            mesh_nodes=(("node", "component"), nodes, _var_attrs(
                mesh["units"], "reference mesh node coordinates (P2 nodes; the first `vertex` are the vertices)",
                coordinate_map=mesh["coordinate_map"])),
            mesh_cells=(("cell", "cell_node"), cells.astype(np.int32), _var_attrs(
                "1", "P2 tetrahedra: node indices, 4 vertices then 6 edge nodes (scikit-fem order)")),
            u=(("sample", "node", "component"), u, _var_attrs("m", "displacement at the P2 nodes")),
            p=(("sample", "vertex"), p, _var_attrs("Pa", "pore pressure at the mesh vertices")),
        )
        coords["component"] = ("component", np.array(["x", "y", "z"]), _var_attrs("1", "Cartesian component"))
    ds = xr.Dataset(data, coords=coords, attrs=attrs)
    if out is not None:
        write_dataset(ds, out)
    return ds


FIELD_VARIABLES = ("u", "p", "mesh_nodes", "mesh_cells")


def write_dataset(ds, path: str) -> None:
    """Write a campaign dataset as netCDF-4, the fields and mesh compressed (zlib 4), through a
    temporary name renamed onto ``path``."""
    from ..commands.common import atomic_write

    encoding = {k: {"zlib": True, "complevel": 4} for k in FIELD_VARIABLES if k in ds.variables}
    atomic_write(path, lambda tmp: ds.to_netcdf(tmp, engine="netcdf4", format="NETCDF4", encoding=encoding))


# attributes that describe how a campaign was run, not what it computed: datasets that differ in
# them may be concatenated (every other attribute must agree)
CAMPAIGN_ATTRS = ("created", "package_version", "title", "design_kind", "design_seed", "design_skip", "fields",
                  "mesh_sha256", "merged_from")
CAMPAIGN_ATTR_PREFIXES = ("bounds_", "adaptive_")


def _same(a, b) -> bool:
    return np.array_equal(np.ravel(np.asarray(a)), np.ravel(np.asarray(b)))


def concat(parts: list, names=None, attrs: dict | None = None, fields: bool = True):
    """Campaign datasets of one model, mesh level, material and FOM revision as one.

    Samples are renumbered 0..n-1 in the order given, ``seeded_from`` follows its sample, chains
    stay distinct.  Every attribute but those of ``CAMPAIGN_ATTRS`` / ``CAMPAIGN_ATTR_PREFIXES``
    must agree (ParameterError naming it and the datasets).  ``fields``: keep the fields, which
    every part must then have on the same reference mesh (nodes equal to 1e-12 of their size,
    the same cells; the mesh's SHA-256 may differ in the last bits between numpy builds);
    False drops them.  The result has the first part's attributes, the design bounds their
    union, ``merged_from`` (a JSON list: name, samples, design of each part) and ``attrs``
    on top.  ``names``: the parts' labels in messages and ``merged_from`` (default "dataset i")."""
    import xarray as xr

    if not parts:
        raise ParameterError("no datasets to concatenate")
    names = [f"dataset {i}" for i in range(len(parts))] if names is None else [str(n) for n in names]
    first = parts[0]
    for d, name in zip(parts[1:], names[1:]):
        for key in sorted(set(first.attrs) | set(d.attrs)):
            if key in CAMPAIGN_ATTRS or key.startswith(CAMPAIGN_ATTR_PREFIXES):
                continue
            if key not in first.attrs or key not in d.attrs or not _same(first.attrs[key], d.attrs[key]):
                raise ParameterError(f"{names[0]} and {name} differ in {key} ({first.attrs.get(key, 'absent')} and "
                                     f"{d.attrs.get(key, 'absent')}): one dataset holds one model, mesh, material "
                                     "and FOM revision")
        if sorted(qoi_names(d)) != sorted(qoi_names(first)):
            raise ParameterError(f"{names[0]} and {name} have different QoIs")
    if fields:
        bare = [n for d, n in zip(parts, names) if "u" not in d.variables]
        if bare:
            raise ParameterError(f"{', '.join(bare)} {'has' if len(bare) == 1 else 'have'} no fields (u, p): "
                                 "leave the fields out (--no-fields)")
        nodes = first["mesh_nodes"].values
        for d, name in zip(parts[1:], names[1:]):
            if (d["mesh_nodes"].shape != nodes.shape or not np.array_equal(d["mesh_cells"].values,
                                                                            first["mesh_cells"].values)
                    or np.abs(d["mesh_nodes"].values - nodes).max() > 1e-12 * np.abs(nodes).max()):
                raise ParameterError(f"{names[0]} and {name} have different reference meshes")
    fixed, sample_offset, chain_offset = [], 0, 0
    for d in parts:
        d = d.drop_vars([v for v in (*FIELD_VARIABLES, "component") if v in d.variables]) if not fields else d.copy()
        seeded = d["seeded_from"].values
        d["seeded_from"] = d["seeded_from"].copy(data=np.where(seeded >= 0, seeded + sample_offset, seeded))
        d["chain"] = d["chain"].copy(data=np.where(d["chain"].values >= 0, d["chain"].values + chain_offset, -1))
        sample_offset += d.sizes["sample"]
        chain_offset = max(chain_offset, int(d["chain"].max()) + 1)
        fixed.append(d.drop_vars("sample"))
    out = xr.concat(fixed, dim="sample", data_vars="minimal", coords="minimal", compat="override",
                    combine_attrs="override")
    out = out.assign_coords(sample=("sample", np.arange(out.sizes["sample"], dtype=np.int32),
                                    _var_attrs("1", "sample index in the design")))
    out.attrs = dict(first.attrs, fields=np.int32(bool(fields)))
    for key in [k for k in first.attrs if k.startswith("bounds_")]:
        if all(key in d.attrs for d in parts):
            b = np.array([np.ravel(d.attrs[key]) for d in parts], float)
            out.attrs[key] = np.array([b[:, 0].min(), b[:, 1].max()])
    if len(parts) > 1:
        out.attrs["merged_from"] = json.dumps([
            {"name": n, "samples": int(d.sizes["sample"]), "design_kind": str(d.attrs.get("design_kind", "")),
             "design_seed": str(d.attrs.get("design_seed", "")), "design_skip": int(d.attrs.get("design_skip", 0)),
             "created": str(d.attrs.get("created", ""))} for d, n in zip(parts, names)])
    out.attrs.update(attrs or {})
    return out


REQUIRED = ("kappa", "width", "speed", "interference", "status", "message", "newton_iterations", "wall_time")


def open_dataset(path: str):
    """Open and validate a campaign dataset; returns an in-memory xarray Dataset.

    Raises ParameterError (one line) for a missing, non-netCDF, foreign or wrong-version file."""
    import xarray as xr

    if not os.path.isfile(path):
        raise ParameterError(f"dataset {path!r} does not exist")
    try:
        with xr.open_dataset(path, engine="netcdf4") as ds:
            ds = ds.load()
    except Exception as exc:
        raise ParameterError(f"{path} is not a readable netCDF file ({type(exc).__name__})") from None
    check_schema(path, ds.attrs, SCHEMA, SCHEMA_VERSION, "snapshot dataset")
    missing = [v for v in REQUIRED if v not in ds.variables]
    if missing:
        raise ParameterError(f"{path} lacks required variables {', '.join(missing)} (schema {SCHEMA_VERSION})")
    if "sample" not in ds.dims:
        raise ParameterError(f"{path} has no 'sample' dimension (schema {SCHEMA_VERSION})")
    return ds


def open_datasets(paths):
    """One dataset from a path or a list of paths (:func:`open_dataset` each, then :func:`concat`
    in the order given, with the fields)."""
    if isinstance(paths, str):
        return open_dataset(paths)
    paths = [str(p) for p in paths]
    if len(paths) == 1:
        return open_dataset(paths[0])
    return concat([open_dataset(p) for p in paths], paths, attrs={"title": " + ".join(paths)})


def qoi_names(ds) -> list[str]:
    """Names of the QoI variables of a campaign dataset."""
    skip = set(REQUIRED) | {"chain", "seeded_from", "u", "p", "mesh_nodes", "mesh_cells", "sample", "component"}
    return [k for k, v in ds.data_vars.items() if k not in skip and v.dims == ("sample",)]


def summary(ds, path: str = "") -> dict:
    """Machine-readable summary of a campaign dataset (SI)."""
    st = ds["status"].values
    out = {
        "file": path, "schema": ds.attrs["schema"], "schema_version": int(ds.attrs["schema_version"]),
        "package_version": ds.attrs.get("package_version"), "created": ds.attrs.get("created"),
        "model": ds.attrs.get("model"), "mesh_level": ds.attrs.get("mesh_level"),
        "samples": int(ds.sizes["sample"]), "ok": int((st == 0).sum()), "failed": int((st == 1).sum()),
        "not_run": int((st == 2).sum()), "fields": "u" in ds.variables,
        "ranges": {k: [float(ds[k].min()), float(ds[k].max())] for k in ("kappa", "width", "speed")},
        "units": {k: ds[k].attrs.get("units") for k in ("kappa", "width", "speed")},
        "qois": qoi_names(ds),
        "failures": [{"sample": int(i), "message": str(ds["message"].values[i])} for i in np.flatnonzero(st == 1)],
    }
    if out["fields"]:
        out["mesh"] = {"nodes": int(ds.sizes["node"]), "vertices": int(ds.sizes["vertex"]),
                       "cells": int(ds.sizes["cell"])}
    return out


# VTK quadratic tetrahedron: vertices 0-3, then edges (0,1), (1,2), (0,2), (0,3), (1,3), (2,3)
_VTK_EDGES = ((0, 1), (1, 2), (0, 2), (0, 3), (1, 3), (2, 3))


def vtk_tetra10(nodes: np.ndarray, cells: np.ndarray) -> np.ndarray:
    """Reorder P2 tetrahedra to VTK's node order: vertices 0, 1, 2 counter-clockwise seen from
    vertex 3 (positive volume; vertices 1 and 2 swapped where the source cell is the other way),
    then each edge node matched to its edge midpoint."""
    out = np.empty_like(cells)
    out[:, :4] = cells[:, :4]
    x = nodes[cells[:, :4]]  # (E, 4, 3)
    volume = np.einsum("ei,ei->e", np.cross(x[:, 1] - x[:, 0], x[:, 2] - x[:, 0]), x[:, 3] - x[:, 0])
    flip = volume < 0
    out[flip, 1], out[flip, 2] = cells[flip, 2], cells[flip, 1]
    edge_nodes = cells[:, 4:]  # (E, 6) in the source order
    xe = nodes[edge_nodes]  # (E, 6, 3)
    for j, (a, b) in enumerate(_VTK_EDGES):
        mid = 0.5 * (nodes[out[:, a]] + nodes[out[:, b]])
        k = np.argmin(np.linalg.norm(xe - mid[:, None, :], axis=2), axis=1)
        out[:, 4 + j] = edge_nodes[np.arange(len(cells)), k]
    return out


def export_vtu(ds, index: int, path: str, source: str = "") -> None:
    """Write sample ``index``'s fields on the physical mesh (width mapped) as a VTU file."""
    import meshio

    from .models import make_model

    n = int(ds.sizes["sample"])
    if not 0 <= index < n:
        raise ParameterError(f"--sample {index} is out of range: allowed 0 .. {n - 1}")
    if "u" not in ds.variables:
        raise ParameterError(f"{source or 'dataset'} has no fields (generated with --no-fields)")
    if int(ds["status"].values[index]) != 0:
        raise ParameterError(f"sample {index} has status {ds['status'].values[index]} (not ok): no fields to export")
    nodes = ds["mesh_nodes"].values
    cells = ds["mesh_cells"].values.astype(np.int64)
    width = float(ds["width"].values[index])
    name = ds.attrs.get("model", "bearing")
    try:
        model = make_model(name, mesh=ds.attrs.get("mesh_level", "coarse"))
        points = model.physical_nodes(nodes, width)
    except ParameterError:
        raise ParameterError(f"{source}: unknown model {name!r}: cannot map the reference mesh") from None
    u = ds["u"].values[index]
    pv = ds["p"].values[index]
    nv = pv.size
    p = np.empty(nodes.shape[0])
    p[:nv] = pv
    # P1 pressure at the edge nodes: mean of the edge's end vertices (exact for P1)
    vtk = vtk_tetra10(nodes, cells)
    for j, (a, b) in enumerate(_VTK_EDGES):
        p[vtk[:, 4 + j]] = 0.5 * (pv[vtk[:, a]] + pv[vtk[:, b]])
    mesh = meshio.Mesh(points, [("tetra10", vtk)], point_data={"displacement": u, "pore_pressure": p})
    from ..commands.common import atomic_write

    def write(tmp):
        meshio.write(tmp, mesh, file_format="vtu")
        _umask_mode(tmp)

    atomic_write(path, write)
