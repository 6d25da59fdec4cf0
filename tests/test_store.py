"""Dataset schema: netCDF readable by xarray and netCDF4 alone, units everywhere, validation
of foreign files, the dataset command, VTU export."""

import json
import os

import netCDF4
import numpy as np
import pytest
import xarray as xr

from porosurrogate.cli import main
from porosurrogate.params import ParameterError
from porosurrogate.snapshots import campaign, store
from porosurrogate.snapshots.design import Design
from porosurrogate.snapshots.models import ConfinedCompressionModel

MODEL = ConfinedCompressionModel(mesh="coarse", steps=3)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    d = tmp_path_factory.mktemp("store")
    design = Design(kappa=[1e-13, 1e-15, 0.0, 1e-16], width=[2e-3, 3e-3, 3e-3, 6e-3], speed=[0.5, 1.0, 1.0, 5.0],
                    kind="file")
    campaign.run_campaign(design, MODEL, str(d / "run"), executor="serial", progress=False)
    path = str(d / "set.nc")
    store.combine(str(d / "run"), path)
    return path, str(d / "run")


def test_netcdf4_alone_reads_it_and_every_variable_has_units(dataset):
    path, _ = dataset
    with netCDF4.Dataset(path) as nc:
        assert nc.schema == store.SCHEMA and int(nc.schema_version) == store.SCHEMA_VERSION
        for attr in ("package_version", "mesh_level", "created", "material_shear_modulus", "material_alpha"):
            assert attr in nc.ncattrs()
        assert nc.dimensions["sample"].size == 4
        for name, var in nc.variables.items():
            assert "units" in var.ncattrs() and "long_name" in var.ncattrs(), name
        assert nc["kappa"].units == "m2" and nc["wall_time"].units == "s" and nc["u"].units == "m"
        assert nc["p"].units == "Pa" and nc["settlement"].units == "m"
        np.testing.assert_array_equal(nc["status"][:], [0, 0, 1, 0])
        assert nc["mesh_cells"].shape[1] == 10


def test_xarray_round_trip_matches_the_records(dataset):
    path, run = dataset
    ds = store.open_dataset(path)
    for i, p in store.finished_samples(run).items():
        rec = store.read_sample(p)
        if rec["status"] == "ok":
            assert ds["settlement"].values[i] == rec["qoi"]["settlement"]
            np.testing.assert_array_equal(ds["u"].values[i], rec["u"])
            np.testing.assert_array_equal(ds["p"].values[i], rec["p"])
    assert "kappa = 0" in str(ds["message"].values[2])
    # the reference mesh is stored once and is consistent with the fields
    assert ds["mesh_nodes"].dims == ("node", "component") and ds.sizes["node"] == ds["u"].shape[1]
    assert ds["mesh_cells"].values[:, :4].max() < ds.sizes["vertex"] <= ds["mesh_cells"].values.max()
    assert store.qoi_names(ds) == list(ConfinedCompressionModel.QOIS)


def test_without_fields(dataset, tmp_path):
    _, run = dataset
    ds = store.combine(run, str(tmp_path / "nf.nc"), fields=False)
    assert "u" not in ds and "mesh_nodes" not in ds
    s = store.summary(store.open_dataset(str(tmp_path / "nf.nc")))
    assert s["fields"] is False and s["samples"] == 4


def test_foreign_and_bad_files_are_refused(tmp_path):
    foreign = str(tmp_path / "foreign.nc")
    xr.Dataset({"a": ("x", np.arange(3.0))}).to_netcdf(foreign)
    with pytest.raises(ParameterError, match="not a porosurrogate snapshot dataset"):
        store.open_dataset(foreign)
    future = str(tmp_path / "future.nc")
    xr.Dataset({"a": ("sample", np.arange(3.0))}, attrs={"schema": store.SCHEMA, "schema_version": 99}).to_netcdf(future)
    with pytest.raises(ParameterError, match="schema_version = 99: this porosurrogate reads schema_version 1"):
        store.open_dataset(future)
    text = tmp_path / "text.nc"
    text.write_text("hello\n")
    with pytest.raises(ParameterError, match="not a readable netCDF file"):
        store.open_dataset(str(text))
    with pytest.raises(ParameterError, match="does not exist"):
        store.open_dataset(str(tmp_path / "nope.nc"))


def test_dataset_info_command(dataset, capsys):
    path, _ = dataset
    assert main(["dataset", "info", path, "--json", "-"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["samples"] == 4 and s["ok"] == 3 and s["failed"] == 1 and s["mesh_level"] == "coarse"
    assert s["schema_version"] == 1 and s["ranges"]["kappa"] == [0.0, 1e-13]
    assert s["failures"][0]["sample"] == 2


def test_dataset_command_errors_are_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.nc"
    bad.write_text("not netcdf")
    assert main(["dataset", "info", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "not a readable netCDF file" in err


def test_dataset_merge_renumbers_the_samples_and_keeps_the_fields(dataset, tmp_path, capsys):
    path, _ = dataset
    out = str(tmp_path / "both.nc")
    assert main(["dataset", "merge", path, path, "--out", out, "--json", "-", "--quiet"]) == 0
    assert json.loads(capsys.readouterr().out)["samples"] == 8
    one, both = store.open_dataset(path), store.open_dataset(out)
    np.testing.assert_array_equal(both["sample"].values, np.arange(8))
    for v in ("kappa", "status", "settlement", "u", "p"):
        np.testing.assert_array_equal(both[v].values, np.concatenate([one[v].values] * 2), err_msg=v)
    s = one["seeded_from"].values
    assert (s >= 0).any(), "the test campaign must have seeded samples"
    np.testing.assert_array_equal(both["seeded_from"].values, np.r_[s, np.where(s >= 0, s + 4, s)])
    c = one["chain"].values
    np.testing.assert_array_equal(both["chain"].values, np.r_[c, c + c.max() + 1])
    np.testing.assert_array_equal(both["mesh_cells"].values, one["mesh_cells"].values)
    parts = json.loads(both.attrs["merged_from"])
    assert [p["name"] for p in parts] == [path, path] and [p["samples"] for p in parts] == [4, 4]
    # what the reduced model trains on: several paths are this concatenation
    xr.testing.assert_equal(store.open_datasets([path, path]), both)


def test_dataset_merge_refuses_other_campaigns_in_one_line(dataset, tmp_path, capsys):
    path, run = dataset
    other = tmp_path / "other.nc"
    ds = store.open_dataset(path)
    ds.attrs["mesh_level"] = "fine"
    ds.to_netcdf(other)
    bare = str(tmp_path / "bare.nc")
    store.combine(run, bare, fields=False)
    out = str(tmp_path / "m.nc")
    cases = [([path, str(other)], "differ in mesh_level (coarse and fine)"),
             ([path, bare], "has no fields (u, p): leave the fields out (--no-fields)")]
    for files, message in cases:
        assert main(["dataset", "merge", *files, "--out", out]) == 2
        err = capsys.readouterr().err.strip()
        assert "\n" not in err and message in err, err
        assert not os.path.exists(out)
    assert main(["dataset", "merge", path, "--out", path]) == 2
    assert "is one of the inputs" in capsys.readouterr().err
    assert main(["dataset", "merge", path, bare, "--out", out, "--no-fields", "--quiet"]) == 0
    merged = store.open_dataset(out)
    assert "u" not in merged and "mesh_nodes" not in merged and int(merged.attrs["fields"]) == 0
    assert merged.sizes["sample"] == 8


# VTK's quadratic tetrahedron (vtkQuadraticTetra): vertices 0-3 with 0, 1, 2 counter-clockwise seen
# from 3, then the mid-edge nodes of (0,1), (1,2), (2,0), (0,3), (1,3), (2,3) -- from the VTK
# documentation, not from the module under test
VTK_TETRA10_EDGES = ((0, 1), (1, 2), (2, 0), (0, 3), (1, 3), (2, 3))


def test_export_vtu(dataset, tmp_path, capsys):
    import meshio

    path, _ = dataset
    out = str(tmp_path / "s1.vtu")
    assert main(["dataset", "export", path, "--sample", "1", "--vtu", out, "--quiet"]) == 0
    m = meshio.read(out)
    ds = store.open_dataset(path)
    cells = m.cells_dict["tetra10"]
    ref_cells = ds["mesh_cells"].values
    # physical coordinates: the unit-cube reference nodes scaled by the width (3 mm) of sample 1
    np.testing.assert_allclose(m.points, 3e-3 * ds["mesh_nodes"].values, rtol=1e-15, atol=0)
    # the same cells, each with the same vertices and the same six edge nodes as the reference mesh
    assert cells.shape == ref_cells.shape
    np.testing.assert_array_equal(np.sort(cells[:, :4], axis=1), np.sort(ref_cells[:, :4], axis=1))
    np.testing.assert_array_equal(np.sort(cells[:, 4:], axis=1), np.sort(ref_cells[:, 4:], axis=1))
    # VTK order, checked geometrically: node 4 + j at the midpoint of VTK edge j, positive volumes
    x = m.points
    for j, (a, b) in enumerate(VTK_TETRA10_EDGES):
        np.testing.assert_allclose(x[cells[:, 4 + j]], 0.5 * (x[cells[:, a]] + x[cells[:, b]]), rtol=0, atol=1e-15)
    e1, e2, e3 = (x[cells[:, k]] - x[cells[:, 0]] for k in (1, 2, 3))
    volume = np.einsum("ei,ei->e", np.cross(e1, e2), e3) / 6.0
    assert (volume > 0).all()
    np.testing.assert_allclose(volume.sum(), 3e-3 ** 3, rtol=1e-12)  # the cube, covered once
    np.testing.assert_array_equal(m.point_data["displacement"], ds["u"].values[1])
    nv = ds.sizes["vertex"]
    pv = ds["p"].values[1]
    pp = m.point_data["pore_pressure"]
    np.testing.assert_array_equal(pp[:nv], pv)
    for a, b in VTK_TETRA10_EDGES:  # P1 pressure at the edge nodes: the mean of the edge's end vertices
        j = VTK_TETRA10_EDGES.index((a, b))
        np.testing.assert_allclose(pp[cells[:, 4 + j]], 0.5 * (pv[cells[:, a]] + pv[cells[:, b]]), rtol=1e-14)
    assert main(["dataset", "export", path, "--sample", "2", "--vtu", out]) == 2  # the failed sample
    assert main(["dataset", "export", path, "--sample", "9", "--vtu", out]) == 2
    assert "allowed 0 .. 3" in capsys.readouterr().err


def test_vtk_order_of_a_single_tetrahedron():
    """A hand-made P2 tetrahedron in scikit-fem's edge order (0,1), (1,2), (0,2), (0,3), (1,3), (2,3),
    negatively oriented: VTK's order swaps vertices 1 and 2 and lists the edge nodes accordingly."""
    X = np.array([[0, 0, 0], [0, 1, 0], [1, 0, 0], [0, 0, 1]], float)  # (1-0) x (2-0) . (3-0) = -1
    edges_skfem = [(0, 1), (1, 2), (0, 2), (0, 3), (1, 3), (2, 3)]
    nodes = np.vstack([X, [0.5 * (X[a] + X[b]) for a, b in edges_skfem]])
    cells = np.arange(10)[None, :]
    vtk = store.vtk_tetra10(nodes, cells)[0]
    # by hand: vertices 0, 2, 1, 3; edges (0,2)->6, (2,1)->5, (1,0)->4, (0,3)->7, (2,3)->9, (1,3)->8
    np.testing.assert_array_equal(vtk, [0, 2, 1, 3, 6, 5, 4, 7, 9, 8])


DATASETS = os.path.join(os.path.dirname(__file__), "..", "datasets")


@pytest.mark.parametrize("name", ["bearing_train.nc", "bearing_test.nc", "bearing_train_fields_ext.nc"])
def test_shipped_datasets_load(name):
    """The shipped bearing datasets (datasets/README.md) are valid schema-1 files with fields."""
    ds = store.open_dataset(os.path.join(DATASETS, name))
    assert ds.attrs["model"] == "bearing" and ds.attrs["mesh_level"] == "coarse"
    ok = ds["status"].values == 0
    assert ok.sum() >= 0.75 * ds.sizes["sample"]
    assert (ds["status"].values != 2).all()  # every sample was run
    for v in ds.variables.values():
        assert "units" in v.attrs and "long_name" in v.attrs
    # fields on the coarse reference mesh, finite for every converged sample
    from porosurrogate.fom.bearing import reference_mesh

    points, tets = reference_mesh("coarse")
    assert ds.sizes["vertex"] == points.shape[0] and ds.sizes["cell"] == tets.shape[0]
    np.testing.assert_array_equal(np.sort(ds["mesh_cells"].values[:, :4], axis=1), np.sort(tets, axis=1))
    np.testing.assert_allclose(ds["mesh_nodes"].values[: points.shape[0]], points, rtol=0, atol=1e-15)
    assert np.isfinite(ds["u"].values[ok]).all() and np.isfinite(ds["p"].values[ok]).all()
    # inside the design bounds of DESIGN.md section 3
    assert ds["kappa"].min() >= 1e-17 and ds["kappa"].max() <= 1e-12
    assert ds["width"].min() >= 1.5e-3 and ds["width"].max() <= 8e-3
    # the stored QoIs are consistent with each other (F_f / (F_f + F_s) on each surface)
    for surface in ("bs", "ls"):
        ff, fs = ds[f"fluid_load_{surface}"].values[ok], ds[f"solid_load_{surface}"].values[ok]
        np.testing.assert_allclose(ds[f"fluid_load_fraction_{surface}"].values[ok], ff / (ff + fs), rtol=1e-12)
    assert (ds["min_gap"].values[ok] > 0).all()


def test_shipped_fields_extension_continues_the_training_design():
    """bearing_train_fields_ext.nc is points 128-255 of the training design with fields: the first
    128 points of bearing_train_ext.nc, whose QoIs its converged samples reproduce, and it joins
    bearing_train.nc as one 256-point dataset with fields (the two meshes agree to round-off)."""
    train = store.open_dataset(os.path.join(DATASETS, "bearing_train.nc"))
    ext = store.open_dataset(os.path.join(DATASETS, "bearing_train_fields_ext.nc"))
    qoi_only = store.open_dataset(os.path.join(DATASETS, "bearing_train_ext.nc"))
    assert ext.attrs["design_kind"] == "sobol" and int(ext.attrs["design_skip"]) == 128
    for name in ("kappa", "width", "speed"):
        np.testing.assert_array_equal(ext[name].values, qoi_only[name].values[:128])
    both = (ext["status"].values == 0) & (qoi_only["status"].values[:128] == 0)
    assert both.sum() >= 120
    np.testing.assert_allclose(ext["total_load"].values[both], qoi_only["total_load"].values[:128][both], rtol=1e-4)
    merged = store.concat([train, ext], names=["bearing_train.nc", "bearing_train_fields_ext.nc"])
    assert merged.sizes["sample"] == 256 and "u" in merged.variables


def test_bearing_reference_mesh_matches_the_solver_numbering():
    """The stored reference mesh, mapped to a width, is the solver's P2 node set in its numbering."""
    from porosurrogate.fom import bearing
    from porosurrogate.params import BearingGeometry, preset
    from porosurrogate.snapshots.models import BearingModel

    fom = bearing.BearingModel(preset("bearing"), BearingGeometry(width=5e-3), "coarse")
    ref = BearingModel(mesh="coarse").reference_mesh()
    mapped = BearingModel(mesh="coarse").physical_nodes(ref["nodes"], 5e-3)
    np.testing.assert_allclose(mapped, fom.space.nodes2_coordinates() * fom.scales.length, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(ref["cells"], fom.space.basis_u.element_dofs.T)
    assert ref["n_vertices"] == fom.space.n_p


def test_bearing_reference_mesh_is_built_without_a_layout_warning(caplog):
    """The reference mesh is rebuilt by every chain of a campaign (every point of an adaptive
    batch): from contiguous arrays, so that scikit-fem neither copies them nor logs a warning on
    stderr each time."""
    import logging

    from porosurrogate.snapshots.models import BearingModel

    with caplog.at_level(logging.WARNING, logger="skfem"):
        BearingModel(mesh="coarse").reference_mesh()
    assert not [r for r in caplog.records if r.name.startswith("skfem")], caplog.text


def test_qoi_metadata_location_rule():
    from porosurrogate.snapshots.models import BEARING_QOIS, metadata_for

    assert metadata_for("peak_pressure", BEARING_QOIS) == ("Pa", "peak pore pressure")
    assert metadata_for("peak_pressure_theta", BEARING_QOIS) == ("rad", "angular position of the peak pore pressure")
    assert metadata_for("min_pressure_z", BEARING_QOIS) == ("m", "axial position of the minimum pore pressure")
    assert metadata_for("peak_von_mises_at_r", BEARING_QOIS) == (
        "m", "radial position of the peak von Mises stress of the solid (Cauchy, effective)")
    for bad in ("creep", "peak_pressure_w", "creep_theta", "creep_at_x"):
        with pytest.raises(KeyError):
            metadata_for(bad, BEARING_QOIS)


def test_reference_mesh_from_a_mesh_a_tuple_or_a_dict():
    """normalise_mesh numbers the P2 nodes of a scikit-fem mesh (or its (points, tets)) as the
    solver's MixedSpace does; a dict passes through with its own entries kept."""
    from porosurrogate.fom.mesh import cube_mesh
    from porosurrogate.fom.space import MixedSpace
    from porosurrogate.snapshots.models import normalise_mesh

    mesh = cube_mesh("coarse")
    want = normalise_mesh(MixedSpace(mesh, intorder=2), "x = X", "1")
    for ref in (mesh, (mesh.p.T, mesh.t.T)):
        got = normalise_mesh(ref, "x = X", "1")
        np.testing.assert_allclose(got["nodes"], want["nodes"], rtol=0, atol=1e-15)
        np.testing.assert_array_equal(got["cells"], want["cells"])
        assert got["n_vertices"] == want["n_vertices"] == mesh.p.shape[1]
        np.testing.assert_array_equal(got["nodes"][: mesh.p.shape[1]], mesh.p.T)
    d = normalise_mesh({"nodes": want["nodes"], "cells": want["cells"], "n_vertices": 8, "units": "m"}, "map", "1")
    assert d["units"] == "m" and d["coordinate_map"] == "map"
    with pytest.raises(TypeError, match="cannot read a reference mesh from int"):
        normalise_mesh(3, "map", "1")


def test_unknown_model_and_bad_model_options():
    from porosurrogate.snapshots.models import make_model

    with pytest.raises(ParameterError, match="model = 'cylinder' is unknown: allowed bearing, confined-compression"):
        make_model("cylinder")
    with pytest.raises(ParameterError, match="steps = 0 is out of range"):
        make_model("confined-compression", steps=0)
    with pytest.raises(ParameterError, match="mesh"):
        make_model("bearing", mesh="medium")
    with pytest.raises(ParameterError, match="initial state has 5 entries"):
        MODEL.solve({"kappa": 1e-15, "width": 3e-3, "speed": 1.0, "interference": 1e-4}, np.zeros(5))
