"""The relax and relax-sweep commands, as a user runs them."""

import json
import subprocess
import sys

import pytest

from porosurrogate.cli import main


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "porosurrogate.cli", *args], capture_output=True, text=True)


def test_relax_json_to_stdout_is_pure_json_and_si():
    out = run_cli("relax", "--test", "load", "--mesh", "coarse", "--steps", "20", "--t-end", "3000", "--json", "-")
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    for key in ("time", "top_displacement", "bottom_pressure", "top_solid_stress", "bottom_solid_stress",
                "top_reaction", "dofs", "wall_time", "params"):
        assert key in data
    assert len(data["time"]) == 21 and data["params"]["kappa"] == 5e-19
    # 10 kPa on 1 mm^2: the top reaction is the applied 0.01 N (compression positive)
    assert data["top_reaction"][-1] == pytest.approx(0.01, rel=1e-6)
    assert data["top_displacement"][-1] > 0 and data["bottom_pressure"][0] > 9e3


@pytest.mark.parametrize("args,fragment", [
    (["--kappa", "-1"], "kappa = -1"),
    (["--kappa", "nan"], "kappa = nan"),
    (["--param", "alpha=2"], "alpha = 2"),
    (["--param", "color=2"], "unknown parameter 'color'"),
    (["--mesh", "huge"], "invalid choice"),
    (["--steps", "1"], "steps = 1"),
    (["--preset", "steel"], "preset = 'steel' is unknown"),
])
def test_bad_input_is_one_line_and_exit_status_2(args, fragment):
    out = run_cli("relax", *args)
    assert out.returncode == 2
    err = out.stderr.strip()
    assert fragment in err and len(err.splitlines()) == 1


def test_plot_and_json_files_written(tmp_path, capsys):
    png, js = tmp_path / "fig.png", tmp_path / "out.json"
    assert main(["relax", "--mesh", "coarse", "--steps", "12", "--quiet", "--plot", str(png), "--json", str(js)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert json.loads(js.read_text())["test"] == "displacement"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fig.png", "out.json"]  # and no temporary files left


def test_relax_sweep_reports_t90(tmp_path):
    js = tmp_path / "sweep.json"
    assert main(["relax-sweep", "--n", "3", "--mesh", "coarse", "--steps", "30", "--quiet",
                 "--json", str(js), "--plot", str(tmp_path / "s.png")]) == 0
    data = json.loads(js.read_text())
    k, t90 = data["kappa"], data["t90"]
    assert len(k) == 3 and all(t90[i] > t90[i + 1] for i in range(2))
    assert (tmp_path / "s.png").stat().st_size > 1000


def _help_subcommands(text: str) -> list[str]:
    """The subcommand names listed by ``porosurrogate --help``: under the ``COMMAND`` heading, one
    per line indented by four spaces (wrapped help text is indented further)."""
    import re

    section = text.split("\n  COMMAND\n", 1)[1].split("\n\n", 1)[0]
    return re.findall(r"^ {4}([a-z][a-z0-9-]*)(?: |$)", section, re.M)


def test_help_lists_every_registered_subcommand():
    """Each module in cli.COMMANDS imports and its NAME is a subcommand of ``--help`` (exactly, not as
    a substring: ``relax`` is also in ``relax-sweep``)."""
    import importlib

    from porosurrogate import cli

    out = run_cli("--help")
    assert out.returncode == 0, out.stderr[-2000:]
    listed = _help_subcommands(out.stdout)
    names = [importlib.import_module(f"porosurrogate.commands.{m}").NAME for m in cli.COMMANDS]
    assert sorted(listed) == sorted(names)
    assert len(set(listed)) == len(listed)
    assert "%%" not in out.stdout  # a percent sign escaped twice shows as "%%"
    for name in names:  # each one's own help works too
        sub = run_cli(name, "--help")
        assert sub.returncode == 0 and f"usage: porosurrogate {name}" in sub.stdout, (name, sub.stderr[-500:])
        assert "%%" not in sub.stdout, name


def test_a_closed_standard_output_ends_quietly():
    """``porosurrogate query ... | head -1``: when the reader closes the pipe, no traceback, status 141."""
    proc = subprocess.Popen([sys.executable, "-m", "porosurrogate.cli", "query", "--kappa", "1e-15", "--width",
                             "3.5e-3", "--speed", "1"], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    proc.stdout.close()  # before the table is written
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=120) == 141, err
    assert "Traceback" not in err and "Broken pipe" not in err, err


def test_an_import_error_in_a_command_module_is_not_hidden(monkeypatch):
    """A command module that fails to import (a missing dependency, a bug) stops the CLI with
    that error instead of silently dropping the subcommand."""
    import importlib

    from porosurrogate import cli

    real = importlib.import_module

    def broken(name, package=None):
        if name == ".commands.relax_sweep":
            raise ImportError("cannot import name 'relaxation_sweep' from 'porosurrogate.fom.relaxation'")
        if name == ".commands.generate":
            raise ModuleNotFoundError("No module named 'netCDF4'", name="netCDF4")
        return real(name, package)

    monkeypatch.setattr(cli.importlib, "import_module", broken)
    with pytest.raises(ImportError, match="relaxation_sweep"):
        cli.build_parser()
    monkeypatch.setattr(cli, "COMMANDS", [c for c in cli.COMMANDS if c != "relax_sweep"])
    with pytest.raises(ModuleNotFoundError, match="netCDF4"):
        cli.build_parser()


def test_a_missing_command_module_is_an_error(monkeypatch):
    """A registered command whose module does not exist is an error, not a silently absent
    subcommand.  (Fails while cli._modules() tolerates missing modules.)"""
    from porosurrogate import cli

    monkeypatch.setattr(cli, "COMMANDS", [*cli.COMMANDS, "no_such_command"])
    with pytest.raises(ModuleNotFoundError, match="no_such_command"):
        cli.build_parser()


def test_solver_failure_is_reported_on_stderr_with_status_1(monkeypatch, capsys):
    import porosurrogate.fom.relaxation as relaxation
    from porosurrogate.fom.newton import ConvergenceError

    def diverge(cfg, progress=True):
        raise ConvergenceError("time step 3 (t = 12 s): line search failed", [1.0, 2.0])

    monkeypatch.setattr(relaxation, "run_relaxation", diverge)
    assert main(["relax", "--quiet", "--json", "-"]) == 1
    out = capsys.readouterr()
    assert out.out == "" and "solver failed: time step 3" in out.err
