"""Tests of repro.io.results: run directories (run.npz + meta.json), provenance, no pickle, atomic writes."""

import dataclasses
import json
import os
from pathlib import Path

import numpy as np
import pytest

from repro.core.analysis import summarize
from repro.errors import DataFormatError
from repro.io import results
from repro.io.config import load_scenario
from repro.io.results import META_FILE, RUN_FILE, is_complete, load_run, read_meta, save_run
from repro.sim.simulate import SimResult, simulate
from repro.solvers.osqp_backend import make_backend

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def scenario():
    return load_scenario(ROOT / "configs" / "hexagon_short.toml")


@pytest.fixture(scope="module")
def result(scenario):
    return simulate(scenario, make_backend, steps=40)  # 2 s of the hexagon


@pytest.fixture(scope="module")
def saved(tmp_path_factory, scenario, result):
    run_dir = tmp_path_factory.mktemp("runs") / "hexagon_short"
    extra = {"wall_time_s": np.float64(1.5), "n_steps": np.int64(40), "flag": np.bool_(True),
             "vec": np.arange(3)}  # numpy scalars and arrays must serialise to plain JSON
    save_run(run_dir, result, scenario, summary=summarize(scenario, result), extra=extra)
    return run_dir


def _copy_run(src: Path, dst: Path) -> Path:
    dst.mkdir(parents=True)
    for name in (RUN_FILE, META_FILE):
        (dst / name).write_bytes((src / name).read_bytes())
    return dst


def _replace_npz(run_dir: Path, raw: bytes | None = None, **arrays) -> None:
    """Write ``arrays`` (or ``raw`` bytes) as run.npz and record its digest in meta.json.

    A consistent but bad archive: the checks behind the digest check must catch it.
    """
    import hashlib

    if raw is None:
        np.savez(run_dir / RUN_FILE, **arrays)
    else:
        (run_dir / RUN_FILE).write_bytes(raw)
    meta = json.loads((run_dir / META_FILE).read_text())
    meta["run_sha256"] = hashlib.sha256((run_dir / RUN_FILE).read_bytes()).hexdigest()
    (run_dir / META_FILE).write_text(json.dumps(meta))


# --------------------------------------------------------------------------------------------------


def test_round_trip_preserves_every_array(saved, result):
    loaded, meta = load_run(saved)
    assert isinstance(loaded, SimResult)
    a, b = result.arrays(), loaded.arrays()
    assert set(a) == set(b)
    for name in a:
        assert b[name].dtype == a[name].dtype, name
        np.testing.assert_array_equal(b[name], a[name])  # lossless (npz stores the raw bytes)
    assert loaded.info == result.info


def test_meta_records_provenance(saved, scenario):
    meta = read_meta(saved)
    assert meta["format_version"] == results.FORMAT_VERSION
    assert meta["config"] == scenario.to_dict()
    assert meta["digest"] == scenario.digest()
    assert meta["seed"] == scenario.scenario.seed
    assert meta["scenario"] == scenario.name and meta["source"] == scenario.source
    assert meta["versions"]["numpy"] == np.__version__ and "python" in meta["versions"]
    assert isinstance(meta["git_revision"], str) and meta["git_revision"]
    assert meta["summary"]["steps"] == 40 and meta["summary"]["n_agents"] == scenario.n_agents
    assert meta["wall_time_s"] == 1.5 and meta["n_steps"] == 40
    assert meta["flag"] is True and meta["vec"] == [0, 1, 2]
    # the config in meta.json is plain data that rebuilds the same scenario
    from repro.io.config import scenario_from_dict

    assert scenario_from_dict(meta["config"]).digest() == scenario.digest()


def test_is_complete_follows_the_digest(saved, scenario, tmp_path):
    assert is_complete(saved, scenario)
    changed = load_scenario(ROOT / "configs" / "hexagon_short.toml", overrides=["nmpc.horizon=11"])
    assert not is_complete(saved, changed)
    assert not is_complete(tmp_path / "nothing-here", scenario)
    partial = _copy_run(saved, tmp_path / "partial")
    (partial / RUN_FILE).unlink()
    assert not is_complete(partial, scenario)


def test_atomic_write_leaves_no_temporary_files(saved):
    assert sorted(p.name for p in saved.iterdir()) == sorted([RUN_FILE, META_FILE])


def test_failed_write_keeps_the_old_files_and_leaves_no_temporaries(saved, scenario, tmp_path):
    run_dir = _copy_run(saved, tmp_path / "run")
    before = {name: (run_dir / name).read_bytes() for name in (RUN_FILE, META_FILE)}

    class Unwritable:
        def __array__(self, *args, **kwargs):
            raise RuntimeError("disk full (simulated)")

    class BadResult:
        info: dict = {}

        def arrays(self):
            return {"x": np.zeros(3), "y": Unwritable()}

    with pytest.raises(RuntimeError, match="disk full"):
        save_run(run_dir, BadResult(), scenario)
    assert sorted(p.name for p in run_dir.iterdir()) == sorted(before)  # no .tmp left behind
    for name, data in before.items():
        assert (run_dir / name).read_bytes() == data  # the previous run is intact


def test_atomic_write_replaces_existing_file(tmp_path):
    path = tmp_path / "a.json"
    results.atomic_write_json(path, {"v": 1})
    results.atomic_write_json(path, {"v": np.float32(2.5)})
    assert json.loads(path.read_text()) == {"v": 2.5}
    assert [p.name for p in tmp_path.iterdir()] == ["a.json"]


# --------------------------------------------------------------------------------------------------
# Bad run directories give DataFormatError (never a traceback from json/numpy, never unpickling)


def test_missing_meta_is_a_data_format_error(tmp_path):
    with pytest.raises(DataFormatError, match="meta.json"):
        load_run(tmp_path)


def test_corrupted_meta_is_a_data_format_error(saved, scenario, tmp_path):
    run_dir = _copy_run(saved, tmp_path / "run")
    (run_dir / META_FILE).write_text('{"format_version": 1, "digest": ')  # truncated write
    with pytest.raises(DataFormatError, match="not valid JSON"):
        load_run(run_dir)
    assert not is_complete(run_dir, scenario)
    (run_dir / META_FILE).write_text("[1, 2, 3]")
    with pytest.raises(DataFormatError, match="format_version"):
        read_meta(run_dir)
    (run_dir / META_FILE).write_text(json.dumps({"format_version": 999}))
    with pytest.raises(DataFormatError, match="format_version 1"):
        read_meta(run_dir)


def test_missing_arrays_are_a_data_format_error(saved, result, tmp_path):
    run_dir = _copy_run(saved, tmp_path / "run")
    arrays = result.arrays()
    arrays.pop("fallback")
    _replace_npz(run_dir, **arrays)
    with pytest.raises(DataFormatError, match="fallback"):
        load_run(run_dir)


class Canary:
    """Unpickling this object creates a directory: proof that pickle data was executed."""

    def __init__(self, path):
        self.path = str(path)

    def __reduce__(self):
        return (os.mkdir, (self.path,))


def test_object_array_in_run_npz_is_refused_and_never_unpickled(saved, result, tmp_path):
    run_dir = _copy_run(saved, tmp_path / "run")
    canary = tmp_path / "unpickled"
    arrays = result.arrays()
    arrays["u"] = np.array([Canary(canary)], dtype=object)
    _replace_npz(run_dir, **arrays)  # savez pickles object arrays
    with pytest.raises(DataFormatError, match="run.npz"):
        load_run(run_dir)
    assert not canary.exists()
    # positive control: the archive really does execute code when unpickled
    with np.load(run_dir / RUN_FILE, allow_pickle=True) as z:
        z["u"]
    assert canary.exists()


def test_pickle_instead_of_npz_is_refused(saved, tmp_path):
    import pickle

    run_dir = _copy_run(saved, tmp_path / "run")
    canary = tmp_path / "unpickled"
    _replace_npz(run_dir, pickle.dumps(Canary(canary)))
    with pytest.raises(DataFormatError):
        load_run(run_dir)
    assert not canary.exists()


def test_saved_npz_loads_without_pickle(saved):
    with np.load(saved / RUN_FILE, allow_pickle=False) as z:
        assert all(z[k].dtype != object for k in z.files)


def test_result_dataclass_fields_are_all_saved(saved):
    names = {f.name for f in dataclasses.fields(SimResult)} - {"info", "trace"}
    with np.load(saved / RUN_FILE, allow_pickle=False) as z:
        assert set(z.files) == names  # a model-plant run without sim.trace has no trace arrays


def test_trace_arrays_round_trip(scenario, result, tmp_path):
    traced = dataclasses.replace(result, trace={"rotor_clipped": np.linspace(0.0, 1.0, result.u.shape[0] * 2)
                                                .reshape(-1, 2)[:, :1].repeat(result.u.shape[1], axis=1)})
    run_dir = save_run(tmp_path / "traced", traced, scenario)
    back, _ = load_run(run_dir)
    assert set(back.trace) == {"rotor_clipped"}
    assert np.array_equal(back.trace["rotor_clipped"], traced.trace["rotor_clipped"])


# --------------------------------------------------------------------------------------------------
# A half-written run is never reused


def test_interrupted_force_rewrite_is_not_reused(saved, scenario, result, tmp_path, monkeypatch):
    """Finished run A in D; a rewrite of B into D dies after run.npz is replaced: A must not reuse D."""
    run_dir = _copy_run(saved, tmp_path / "D")
    assert is_complete(run_dir, scenario)  # positive control: the finished run A is reusable
    other = dataclasses.replace(result, x=result.x[:10], u=result.u[:10])  # "B": other arrays
    real = results.atomic_write_json

    def die_before_meta(path, data):  # the process is killed between the two renames
        raise KeyboardInterrupt

    monkeypatch.setattr(results, "atomic_write_json", die_before_meta)
    with pytest.raises(KeyboardInterrupt):
        save_run(run_dir, other, scenario)
    monkeypatch.setattr(results, "atomic_write_json", real)
    with np.load(run_dir / RUN_FILE) as z:
        assert z["x"].shape[0] == 10  # run.npz now holds B's arrays, meta.json still A's
    assert read_meta(run_dir)["digest"] == scenario.digest()
    assert not is_complete(run_dir, scenario)
    with pytest.raises(DataFormatError, match="describes other arrays"):
        load_run(run_dir)


def test_run_without_recorded_digest_is_not_reused(saved, scenario, tmp_path):
    run_dir = _copy_run(saved, tmp_path / "old")
    meta = json.loads((run_dir / META_FILE).read_text())
    del meta["run_sha256"]  # a run written before digests were recorded
    (run_dir / META_FILE).write_text(json.dumps(meta))
    assert not is_complete(run_dir, scenario)


def test_meta_that_is_a_directory_or_not_utf8_is_one_error(saved, tmp_path):
    run_dir = _copy_run(saved, tmp_path / "bad")
    (run_dir / META_FILE).write_bytes(b'{"format_version": 1, "x": "\xff"}')
    with pytest.raises(DataFormatError, match="UTF-8"):
        read_meta(run_dir)
    (run_dir / META_FILE).unlink()
    (run_dir / META_FILE).mkdir()
    with pytest.raises(DataFormatError, match="cannot read"):
        read_meta(run_dir)


def test_the_issue_sequence_through_the_cli(tmp_path, monkeypatch, capsys):
    """Finished A in D; `simulate --force` B into D dies after run.npz is replaced; plain A simulates again."""
    from repro import cli

    a = [str(ROOT / "configs" / "hexagon_short.toml"), "--set", "sim.duration=0.5", "--set",
         "scenario.snapshot_times=[]", "--out", str(tmp_path / "D"), "--no-progress"]
    b = a[:1] + ["--set", "law.gamma=1.5"] + a[1:]
    assert cli.main(["simulate", *a]) == 0
    assert "reused" in (cli.main(["simulate", *a]), capsys.readouterr().out)[1]  # positive control
    real = results.atomic_write_json

    def killed(path, data):  # the kill lands between the run.npz and the meta.json renames
        if Path(path).name == META_FILE:
            raise KeyboardInterrupt
        real(path, data)

    monkeypatch.setattr(results, "atomic_write_json", killed)
    assert cli.main(["simulate", *b, "--force"]) == 130  # interrupted
    monkeypatch.setattr(results, "atomic_write_json", real)
    capsys.readouterr()
    assert cli.main(["simulate", *a]) == 0
    out = capsys.readouterr().out
    assert "reused" not in out and "wrote" in out
    loaded, meta = load_run(tmp_path / "D")
    assert meta["config"]["law"]["gamma"] != 1.5  # D now holds A's arrays with A's meta
