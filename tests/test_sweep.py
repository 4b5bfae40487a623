"""puma-train sweep: a grid of configurations x seeds, checked up front, resumable, the same on every executor."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import pytest

from baselines.learning.cli import main as puma_train
from baselines.learning.manifest import MANIFEST, MODEL_ZIP, read_manifest
from baselines.learning.sweep import load_sweep, run_sweep
from baselines.learning.train import main as train_main

TINY = """
[defaults]
algo = "sac"
timesteps = 120
net = [16, 16]
learning_starts = 40
eval_every = 60
checkpoint_every = 60
validation_episodes = 1
"""


def _write(tmp_path: Path, runs: str, head: str = TINY) -> Path:
    path = tmp_path / "sweep.toml"
    path.write_text(head + runs)
    return path


def test_a_sweep_trains_each_seed_once_and_a_rerun_trains_nothing(tmp_path: Path) -> None:
    """Every (configuration, seed) becomes <name>-s<seed> with that seed; a second run finds them finished."""
    path = _write(tmp_path, "\n[runs.tiny]\nseeds = [0, 3]\naction_repeat = 20\n")
    runs = load_sweep(path, tmp_path / "models")
    statuses = run_sweep(runs)
    assert [status for _, status in statuses] == ["trained", "trained"]
    for seed in (0, 3):
        manifest = read_manifest(tmp_path / "models" / f"tiny-s{seed}")
        assert manifest["seed"] == seed and manifest["config"]["action_repeat"] == 20
        assert manifest["total_timesteps"] >= 120
    before = (tmp_path / "models" / "tiny-s0" / MODEL_ZIP).read_bytes()
    assert [status for _, status in run_sweep(runs)] == ["finished", "finished"]
    assert (tmp_path / "models" / "tiny-s0" / MODEL_ZIP).read_bytes() == before


def test_local_processes_train_the_models_serial_training_does(tmp_path: Path) -> None:
    """The process executor trains the serial executor's networks, bit for bit, with its validation returns."""
    path = _write(tmp_path, "\n[runs.tiny]\nseeds = [1]\n")
    run_sweep(load_sweep(path, tmp_path / "serial"))
    run_sweep(load_sweep(path, tmp_path / "process"), "process", 2)
    serial, process = (tmp_path / kind / "tiny-s1" for kind in ("serial", "process"))
    assert read_manifest(serial)["validation"]["returns"] == read_manifest(process)["validation"]["returns"]
    # Every member but SB3's "data", which names the output directory (its TensorBoard path).
    with zipfile.ZipFile(serial / MODEL_ZIP) as a, zipfile.ZipFile(process / MODEL_ZIP) as b:
        assert a.namelist() == b.namelist()
        assert all(a.read(n) == b.read(n) for n in a.namelist() if n != "data")


def test_a_sweep_resumes_an_interrupted_run_from_its_checkpoint(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A run with a checkpoint but no finished model is resumed from it, not started again."""
    path = _write(tmp_path, "\n[runs.tiny]\nseeds = [0]\n")
    (run,) = load_sweep(path, tmp_path / "models")
    config = run.train_config()
    # The same run to 60 steps, as a killed sweep leaves it: a checkpoint, then the manifest removed.
    argv = config.command(Path(run.out)).split()[1:]
    argv[argv.index("--timesteps") + 1] = "60"
    assert train_main([*argv, "--no-progress"]) == 0
    (Path(run.out) / MANIFEST).unlink()
    capsys.readouterr()
    run_sweep([run])
    assert f"resuming {run.out} at 60" in capsys.readouterr().out
    assert read_manifest(run.out)["total_timesteps"] == 120


@pytest.mark.parametrize(
    ("runs", "message"),
    [
        ("\n[runs.tiny]\nseeds = [0]\nlearning_rate = 0.1\n", r"run 'tiny': unknown options \['learning_rate'\]"),
        ("\n[runs.tiny]\nseeds = []\n", "'seeds' must be a non-empty list"),
        ("\n[runs.tiny]\nseeds = [0, 0]\n", "'seeds' must be a non-empty list of distinct"),
        ("\n[runs.tiny]\nseeds = [0]\nseed = 1\n", "use 'seeds'"),
        ('\n[runs."../up"]\nseeds = [0]\n', "a name of letters"),
        (
            "\n[runs.ok]\nseeds = [0]\n[runs.bad]\nseeds = [0]\naction_scale = 'huge'\n",
            "run 'bad' seed 0: --action-scale",
        ),
        ("\n[runs.tiny]\nseeds = [950]\n", r"run 'tiny' seed 950: --seed must be in \[0, 899\]"),
        ("seeds = [0]\n[runs.tiny]\nseeds = [1]\n", "seeds belong to each"),
    ],
)
def test_a_bad_sweep_file_is_refused_whole_before_anything_trains(tmp_path: Path, runs: str, message: str) -> None:
    """A bad run anywhere in the file is a ValueError naming the run and what is allowed, and nothing is written."""
    path = _write(tmp_path, runs)
    with pytest.raises(ValueError, match=message):
        load_sweep(path, tmp_path / "models")
    assert not (tmp_path / "models").exists()


def test_the_command_line_reports_each_run_and_refuses_a_bad_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """puma-train sweep prints one status line per run; an unreadable file is a usage error (exit 2)."""
    path = _write(tmp_path, "\n[runs.tiny]\nseeds = [2]\n")
    assert puma_train(["sweep", str(path), "--out", str(tmp_path / "m")]) == 0
    assert "tiny-s2: trained" in capsys.readouterr().out
    (tmp_path / "bad.toml").write_text("[runs\n")
    with pytest.raises(SystemExit) as exc:
        puma_train(["sweep", str(tmp_path / "bad.toml")])
    assert exc.value.code == 2
    assert json.loads((tmp_path / "m" / "tiny-s2" / MANIFEST).read_text())["seed"] == 2


@pytest.mark.xdist_group("ray")  # one Ray instance at a time when the suite runs on 2 workers
@pytest.mark.timeout(300)
def test_a_ray_sweep_lands_the_models_serial_training_gives(tmp_path: Path) -> None:
    """On a local Ray instance on loopback, the sweep's model has the serial run's validation returns."""
    ray = pytest.importorskip("ray")
    path = _write(tmp_path, "\n[runs.tiny]\nseeds = [4]\n")
    run_sweep(load_sweep(path, tmp_path / "serial"))
    ray.init(num_cpus=1, include_dashboard=False, log_to_driver=False)
    assert {node["NodeManagerAddress"] for node in ray.nodes()} == {"127.0.0.1"}
    try:
        run_sweep(load_sweep(path, tmp_path / "ray"), "ray", 1)
    finally:
        ray.shutdown()
    serial, on_ray = (read_manifest(tmp_path / kind / "tiny-s4") for kind in ("serial", "ray"))
    assert on_ray["validation"]["returns"] == serial["validation"]["returns"]


def test_a_workers_files_land_as_a_model_directory_elsewhere(tmp_path: Path) -> None:
    """What a worker returns is enough for load_policy on a machine that has only those files."""
    from baselines.learning.learned import load_policy
    from baselines.learning.sweep import SweepRun, land, train_run

    (run,) = load_sweep(_write(tmp_path, "\n[runs.tiny]\nseeds = [5]\n"), tmp_path / "worker")
    files = train_run(run)
    driver = SweepRun(run.name, run.config, str(tmp_path / "driver" / "tiny-s5"))
    land(driver, files)
    assert sorted(p.name for p in Path(driver.out).iterdir()) == sorted(files)
    assert load_policy(driver.out).predict(load_policy(run.out).make_env("train").reset(seed=0)[0])[0].shape == (6,)


@pytest.mark.parametrize(
    "path", sorted(Path(__file__).resolve().parents[1].glob("sweeps/*.toml")), ids=lambda p: p.name
)
def test_every_shipped_sweep_file_loads(path: Path, tmp_path: Path) -> None:
    """The sweep files in sweeps/ parse and every run's options are accepted."""
    assert load_sweep(path, tmp_path)


def test_a_model_from_before_an_option_existed_counts_as_finished(tmp_path: Path) -> None:
    """A finished manifest whose config lacks options added since (at their defaults) is not trained again."""
    from baselines.learning.sweep import finished

    (run,) = load_sweep(_write(tmp_path, "\n[runs.tiny]\nseeds = [0]\n"), tmp_path / "models")
    run_sweep([run])
    path = Path(run.out) / MANIFEST
    manifest = json.loads(path.read_text())
    for name in ("obs_norm", "obs_blocks", "ars_noise", "ars_step", "terminate_error"):
        del manifest["config"][name]
    path.write_text(json.dumps(manifest))
    assert finished(run)
    manifest["config"]["gamma_typo"] = 1
    path.write_text(json.dumps(manifest))
    assert not finished(run)


def test_a_directory_of_other_settings_is_refused_before_anything_trains(tmp_path: Path) -> None:
    """A run whose directory holds another config stops the sweep before any run trains, naming the options."""
    path = _write(tmp_path, "\n[runs.a]\nseeds = [0]\n[runs.b]\nseeds = [0]\n")
    a, b = load_sweep(path, tmp_path / "models")
    Path(b.out).mkdir(parents=True)
    (Path(b.out) / "config.json").write_text(json.dumps({**b.config, "action_repeat": 20}))
    with pytest.raises(ValueError, match=r"b-s0 holds a run with other settings \(action_repeat\)"):
        run_sweep([a, b])
    assert not Path(a.out).exists()
