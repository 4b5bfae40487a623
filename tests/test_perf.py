"""puma-bench perf: every figure is computed from its own samples, and the fast paths change nothing."""

from __future__ import annotations

import json
import statistics
from pathlib import Path

import numpy as np
import pytest

from controllers.registry import CONTROLLER_NAMES
from puma_envs.actuation import Actuator, actuate
from puma_envs.constants import N_JOINTS, PEAK_TORQUES
from puma_envs.model import RigidBodyModel


def test_perf_writes_medians_and_ratios_of_its_own_samples(tmp_path: Path) -> None:
    """perf.json holds the raw samples; each median, min, max and ratio is computed from them."""
    from baselines.bench.perf import BARE, BARE_FALLING, RESET_SCENARIOS, STEP_CASES, run

    text = run(tmp_path, repeats=2, steps=300, resets=3, rss_cycles=10, vector_sizes=(2,), ppo_envs=2)
    data = json.loads((tmp_path / "perf.json").read_text())
    rates = data["step_rates"]
    assert set(rates) >= {BARE, BARE_FALLING, *(label for label, *_ in STEP_CASES)}
    for row in rates.values():
        assert len(row["samples"]) == 2
        assert row["median"] == statistics.median(row["samples"])
        assert row["min"] == min(row["samples"]) and row["max"] == max(row["samples"])
    bare = rates[BARE]["samples"]
    torque = rates["torque, nominal"]
    assert torque["ratio_to_bare"]["median"] == pytest.approx(
        statistics.median([t / b for t, b in zip(torque["samples"], bare, strict=True)])
    )
    assert list(data["reset_ms"]) == list(RESET_SCENARIOS)
    assert data["reset_ms"]["paper-tracking"]["ratio_to_nominal"] == 1.0
    assert set(data["controller_us"]) == set(CONTROLLER_NAMES)
    assert all(c["median_us"] > 0 for c in data["controller_us"].values())
    assert len(data["paper_episode_s"]) == 6
    assert set(data["rss_mb"]) == {"10"}
    assert "| torque, nominal |" in text and (tmp_path / "perf.md").read_text().endswith(text + "\n")
    # The page names the command that made it, with every setting that is not the default.
    made_by = f"Made by `puma-bench perf --out {tmp_path} --repeats 2 --steps 300 --resets 3 --rss-cycles 10`."
    assert made_by in (tmp_path / "perf.md").read_text()
    assert data["vector_rss_mb_per_arm"] > 0
    vector = data["vector"]["torque, N=2"]
    assert vector["rate"]["max"] >= vector["rate"]["median"] >= vector["rate"]["min"] > 0
    assert vector["single"]["median"] > 0 and "| torque, N=2 |" in text
    native, dummy = data["ppo"]["native"]["learn"]["samples"], data["ppo"]["dummy"]["learn"]["samples"]
    ratio = f"{statistics.median([a / b for a, b in zip(native, dummy, strict=True)]):.2f}"
    native_row = next(line for line in text.splitlines() if line.startswith("| native |"))
    assert native_row.split(" | ")[2] == ratio


@pytest.mark.parametrize("limits", [None, np.asarray(PEAK_TORQUES)])
def test_torque_actions_inside_the_limits_skip_saturation_with_the_same_result(
    limits: np.ndarray | None, rng: np.random.Generator
) -> None:
    """The torque-mode shortcut (action bound within the limits) gives the full clip-then-saturate result."""
    bound = np.asarray(PEAK_TORQUES) if limits is not None else np.full(N_JOINTS, 1e6)
    fast = Actuator(action_bound=bound, torque_limits=limits, linearize=False)
    assert fast.cannot_saturate
    # Twice the bound as limits: the same numbers through the general path.
    general = Actuator(action_bound=bound, torque_limits=None if limits is None else 2 * limits, linearize=False)
    model = RigidBodyModel()
    q = qd = np.zeros(N_JOINTS)
    for _ in range(50):
        action = rng.uniform(-2.0, 2.0, N_JOINTS) * bound
        a, b = actuate(fast, action, q, qd, model), actuate(general, action, q, qd, model)
        assert np.array_equal(a.torque, np.minimum(np.maximum(action, -bound), bound))
        assert np.array_equal(a.torque, b.torque) and np.array_equal(a.clipped, b.clipped)
        assert not a.saturated.any() and not b.saturated.any()
    tight = Actuator(action_bound=bound, torque_limits=bound / 2, linearize=False)
    assert not tight.cannot_saturate
    assert actuate(tight, bound * 0.9, q, qd, model).saturated.all()


def test_against_times_each_checkouts_own_package_and_pairs_the_ratios(tmp_path: Path) -> None:
    """--against runs the same loops on the other checkout's puma_envs; each ratio is this / other per repetition."""
    import shutil

    from baselines.bench.perf import AGAINST_STEP_CASES, AGAINST_VECTOR_CASES, against_rates, against_table

    root = Path(__file__).resolve().parent.parent
    other = tmp_path / "other"
    shutil.copytree(root / "puma_envs", other / "puma_envs", ignore=shutil.ignore_patterns("__pycache__"))
    result = against_rates(root, other, repeats=2, steps=40)
    assert result["roots"] == {"this": str(root / "puma_envs"), "other": str(other / "puma_envs")}
    rows = result["rows"]
    assert list(rows) == [label for label, *_ in (*AGAINST_STEP_CASES, *AGAINST_VECTOR_CASES)]
    for row in rows.values():
        assert row["ratio"]["min"] <= row["ratio"]["median"] <= row["ratio"]["max"]
        assert row["best_ratio"] == row["this"]["max"] / row["other"]["max"]
        assert row["this"]["min"] > 0 and row["other"]["min"] > 0
    table = against_table(result)
    low = {"rows": {"x": {**rows[next(iter(rows))], "best_ratio": 0.9}}}
    assert table.count("| yes |") + table.count("| **no** |") == len(rows)
    assert "| **no** |" in against_table({**result, **low})
    with pytest.raises(ValueError, match="a directory holding puma_envs"):
        against_rates(root, tmp_path / "nothing", repeats=1, steps=1)


def test_against_only_writes_the_paired_table_and_says_how_it_was_made(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """--against-only times only the paired rows into out/against.{json,md}; without --against it is refused."""
    import shutil

    from baselines.cli import main as bench_main

    root = Path(__file__).resolve().parent.parent
    other = tmp_path / "other"
    shutil.copytree(root / "puma_envs", other / "puma_envs", ignore=shutil.ignore_patterns("__pycache__"))
    monkeypatch.chdir(root)
    out = tmp_path / "out"
    with pytest.raises(SystemExit):
        bench_main(["perf", "--against-only", "--out", str(out)])
    assert "--against-only needs --against" in capsys.readouterr().err and not out.exists()
    assert (
        bench_main(
            ["perf", "--against-only", "--out", str(out), "--against", str(other), "--repeats", "1", "--steps", "30"]
        )
        == 0
    )
    written = json.loads((out / "against.json").read_text())
    assert set(written) == {"repeats", "steps", "against"} and written["repeats"] == 1
    text = (out / "against.md").read_text()
    assert f"Made by `puma-bench perf --against-only --out {out} --against {other} --repeats 1 --steps 30`" in text
    assert text.count("| yes |") + text.count("| **no** |") == len(written["against"]["rows"])
