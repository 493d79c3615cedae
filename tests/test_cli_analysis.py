"""`jaxdig analyze`, `jaxdig plot` and `jaxdig table` on one small tiny run
(shared by the module): what they print and write agrees with the results
file, they never import JAX, and bad inputs give one-line errors that name
the file, with exit status 2."""

import subprocess
import sys

import numpy as np
import pytest
import xarray as xr

import jaxdig
from jaxdig import analysis, cli, plots, results


@pytest.fixture(scope="module")
def run_file(tmp_path_factory):
    """tiny, 2 realisations, 30 bumps, seed 1: 3 and 2 ejections."""
    ds = jaxdig.run(jaxdig.preset("tiny"), realisations=2, seed=1, max_bumps=30,
                    strategy="map")
    path = tmp_path_factory.mktemp("cli_analysis") / "tiny.nc"
    results.save(ds, path)
    return path


def _main(capsys, *argv):
    code = cli.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def test_analyze_prints_the_row_and_writes_the_analysis(run_file, tmp_path, capsys):
    out = tmp_path / "a.nc"
    code, text, err = _main(capsys, "analyze", run_file, "--out", out, "--bootstrap", "50")
    assert code == 0, err
    ds = results.load(run_file)
    a = analysis.load(out)
    # the intervals are the distances between the relaxed positions at the ejections
    for r in range(ds.sizes["realisation"]):
        ok = results.valid_bumps(ds).values[r] & (ds.bump_kind.values[r] == results.BUMP_EJECTION)
        pos = ds.digger_position.values[r][ok]
        steps = np.hypot(*np.diff(pos, axis=0).T)
        np.testing.assert_allclose(a.delta_L.values[r, :steps.size], steps, rtol=1e-12)
        pushes = np.diff(ds.n_push.values[r][ok])
        np.testing.assert_array_equal(a.delta_N_push.values[r, :pushes.size], pushes)
    np.testing.assert_array_equal(a.n_push_total.values, ds.n_push_total.values)
    assert a.attrs["n_boot"] == 50
    lines = text.strip().splitlines()
    assert lines[0].split()[:3] == ["scene", "source", "R"] and lines[2].startswith("tiny")
    mean = ds.n_push_total.values.mean()
    assert f"{mean:.1f} ± {ds.n_push_total.values.std(ddof=1):.1f}" in lines[2]
    assert "analysis written to" in err


def test_analyze_never_imports_jax(run_file, tmp_path):
    code = ("import sys; from jaxdig import cli; "
            f"rc = cli.main(['analyze', {str(run_file)!r}, '--out', "
            f"{str(tmp_path / 'b.nc')!r}, '--bootstrap', '0', '--markdown']); "
            "print('JAX' if 'jax' in sys.modules else 'no JAX', rc)")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip().endswith("no JAX 0")
    assert p.stdout.startswith("| scene | source |")


def test_default_analysis_file_sits_beside_the_results(run_file, capsys):
    code, _, err = _main(capsys, "analyze", run_file, "--bootstrap", "0")
    assert code == 0, err
    assert (run_file.parent / "tiny.analysis.nc").exists()


def test_plot_writes_the_figures(run_file, tmp_path, capsys):
    out = tmp_path / "figs"
    code, text, err = _main(capsys, "plot", run_file, "--out", out, "--bootstrap", "0",
                            "--realisation", "1")
    assert code == 0, err
    assert sorted(p.name for p in out.iterdir()) == sorted(plots.FIGURES)
    assert text.split() == [str(out / name) for name in plots.FIGURES]
    for name in plots.FIGURES:
        assert (out / name).read_bytes().startswith(b"\x89PNG")


def test_table_of_results_and_analysis_files(run_file, tmp_path, capsys):
    out = tmp_path / "a.nc"
    assert _main(capsys, "analyze", run_file, "--out", out, "--bootstrap", "0")[0] == 0
    code, text, err = _main(capsys, "table", run_file, out, "--markdown", "--bootstrap", "0",
                            "--out", tmp_path / "t.md")
    assert code == 0, err
    rows = [line for line in text.splitlines() if line.startswith("| tiny")]
    assert [row.split("|")[1].strip() for row in rows] == ["tiny", "tiny#2"]
    assert rows[0].split("|")[3:] == rows[1].split("|")[3:]  # same run, same numbers
    assert (tmp_path / "t.md").read_text() == text


@pytest.fixture
def bad_files(tmp_path, run_file):
    junk = tmp_path / "junk.nc"
    junk.write_bytes(b"not a netCDF file at all" * 20)
    foreign = tmp_path / "foreign.nc"
    xr.Dataset({"v": ("x", [1.0, 2.0])}).to_netcdf(foreign)
    gutted = tmp_path / "gutted.nc"
    results.save(results.load(run_file).drop_vars("bump_kind"), gutted)
    analysed = tmp_path / "analysed.nc"
    analysis.save(analysis.analyze(results.load(run_file), n_boot=0), analysed)
    return {"missing": tmp_path / "missing.nc", "junk": junk, "foreign": foreign,
            "gutted": gutted, "analysed": analysed, "directory": tmp_path}


@pytest.mark.parametrize("command", ["analyze", "plot", "table"])
@pytest.mark.parametrize("kind, needle", [
    ("missing", "no such file"),
    ("junk", "not a readable netCDF file"),
    ("foreign", "not a jaxdig results or analysis file"),
    ("gutted", "lacks bump_kind"),
    ("directory", "is a directory"),
    ("analysed", "an analysis file"),
])
def test_bad_inputs_give_one_line_naming_the_file(bad_files, tmp_path, capsys, command, kind,
                                                  needle):
    if command == "table" and kind == "analysed":
        pytest.skip("table accepts analysis files")
    path = bad_files[kind]
    extra = {"analyze": ["--out", tmp_path / "x.nc"], "plot": ["--out", tmp_path / "figs"],
             "table": []}[command]
    code, out, err = _main(capsys, command, path, *extra)
    assert code == 2
    assert err.startswith(f"jaxdig: error: {path}") and needle in err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err


def test_bad_options_and_outputs(run_file, tmp_path, capsys):
    code, _, err = _main(capsys, "analyze", run_file, "--out", run_file)
    assert code == 2 and "is the input file" in err
    code, _, err = _main(capsys, "analyze", run_file, "--out", tmp_path / "no" / "a.nc")
    assert code == 2 and "does not exist" in err
    (tmp_path / "file").write_text("")
    code, _, err = _main(capsys, "plot", run_file, "--out", tmp_path / "file")
    assert code == 2 and "not a directory" in err
    code, _, err = _main(capsys, "plot", run_file, "--out", tmp_path / "f", "--realisation", "9")
    assert code == 2 and "realisation = 9" in err and str(run_file) in err
    with pytest.raises(SystemExit) as exc:
        cli.main(["analyze", str(run_file), "--bins-per-decade", "0"])
    assert exc.value.code == 2
    assert "--bins-per-decade: '0' must be a finite number > 0" in capsys.readouterr().err


def test_reproduce_table1_script_reuses_saved_runs(run_file, tmp_path):
    """The script on the tiny run saved by the fixture: it reuses the run
    (no simulation), writes the table beside the command and every figure."""
    import shutil
    from pathlib import Path

    script = Path(__file__).resolve().parents[1] / "scripts" / "reproduce_table1.py"
    out = tmp_path / "table1"
    out.mkdir()
    shutil.copy(run_file, out / "tiny.nc")
    args = ["--scenes", "tiny", "--realisations", "2", "--max-bumps", "30", "--seed", "1",
            "--bootstrap", "20", "--out", str(out), "--quiet"]
    p = subprocess.run([sys.executable, str(script), *args], capture_output=True, text=True,
                       timeout=300)
    assert p.returncode == 0, p.stderr
    assert "tiny: reusing" in p.stderr
    table = (out / "table1.md").read_text()
    assert "--scenes tiny --realisations 2" in table and "| tiny | jaxdig | 2 |" in table
    ds = results.load(run_file)
    assert f"{ds.n_push_total.values.mean():.1f} ±" in table
    assert analysis.load(out / "tiny.analysis.nc").attrs["n_boot"] == 20
    assert "## Fidelity: each column against the paper's" in table
    assert "| tiny | - | - |" not in table and "of 6 |" in table
    assert "| tiny | 2 | " in table   # the wall-time table
    for name in ("caging.png", "caging_pushes.png", "densities.png", "delta_L_vs_delta_N.png",
                 "force_densities.png"):
        assert (out / "figures" / name).read_bytes().startswith(b"\x89PNG")
    assert sorted(p.name for p in (out / "figures" / "tiny").iterdir()) == sorted(plots.FIGURES)


def test_reproduce_table1_wall_times_of_a_pooled_table(run_file):
    """Rows run together on one pool (``table_row.py --together``) have no
    wall time of their own: the table says when each row ended and how long
    the whole table took; a row run alone gives its own time."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "scripts" / "reproduce_table1.py"
    spec = importlib.util.spec_from_file_location("reproduce_table1", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    pooled = results.load(run_file)
    pooled.attrs.update({"together_row_end_s": 120.0, "table_wall_s": 300.0})
    alone = results.load(run_file)
    alone.attrs["row_wall_s"] = 90.0
    text = mod.wall_times({"pooled": pooled, "alone": alone})
    assert "| pooled | " in text and "done after 2.0 min of the table |" in text
    assert "| alone | " in text and "| 1.5 min |" in text
    assert "5.0 min for the table" in text


def test_reproduce_table1_reads_the_presets_or_spec():
    """``--reading spec`` runs SPEC's reading of each row (the committed
    benchmarks/runs/table1_spec), the default the presets themselves."""
    import importlib.util
    from pathlib import Path

    import jaxdig
    from jaxdig.scene import Scene

    path = Path(__file__).resolve().parents[1] / "scripts" / "reproduce_table1.py"
    spec = importlib.util.spec_from_file_location("reproduce_table1", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert mod.scene_for("paper-0.762") == jaxdig.preset("paper-0.762")
    spec_row = mod.scene_for("paper-0.762", "spec", 200)
    assert spec_row.contact.mu == 5.0 and spec_row.container.width == 20.556
    assert spec_row.relax.method == "hybrid" and spec_row.stop.max_bumps == 200
    assert spec_row.replace({"stop.max_bumps": Scene().stop.max_bumps}) == Scene(name="paper-0.762")
    assert mod.parse_args(["--reading", "spec"]).reading == "spec"
