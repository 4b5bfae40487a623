"""The record key: the code digest follows what evaluation imports, and a model enters by content, not place."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from baselines.code_digest import PACKAGES, import_closure, source_digest
from baselines.jobs import PolicySpec, make_job

ROOT = Path(__file__).resolve().parents[1]
STUDENT = ROOT / "models" / "dagger-ctc-s0"


def _copy_tree(to: Path) -> Path:
    for package in PACKAGES:
        shutil.copytree(ROOT / package, to / package, ignore=shutil.ignore_patterns("__pycache__", "*.egg-info"))
    return to


@pytest.fixture(scope="module")
def tree(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A copy of the three packages somewhere else."""
    return _copy_tree(tmp_path_factory.mktemp("tree"))


@pytest.mark.parametrize(
    ("module", "changes"),
    [
        ("controllers/ctc.py", True),  # a classical law's evaluation
        ("controllers/observer.py", True),
        ("puma_envs/env.py", True),  # every kind's
        ("puma_envs/assets/puma560.urdf", True),  # the arm the plant loads
        ("baselines/learning/learned.py", True),  # a model directory's (an imitation student's) loader
        ("baselines/learning/exported.py", True),  # its fixed-order network
        ("baselines/learning/stack.py", True),
        ("baselines/learning/external.py", True),  # an SB3 zip's and a zoo run's loader
        ("baselines/evaluate.py", True),
        ("baselines/learning/train.py", False),  # puma-train's command line
        ("baselines/learning/imitation.py", False),  # puma-train imitate
        ("baselines/bench/compare.py", False),  # the pages
        ("baselines/cli.py", False),
    ],
)
def test_the_digest_changes_with_what_evaluation_runs_and_only_with_it(tree: Path, module: str, changes: bool) -> None:
    """Editing a file that evaluating a job imports (or loads) changes the digest; editing any other leaves it."""
    assert source_digest(tree) == source_digest(ROOT)  # the same tree elsewhere: the same digest
    path = tree / module
    original = path.read_bytes()
    try:
        path.write_bytes(original + (b"\n<!-- a change -->\n" if path.suffix == ".urdf" else b"\n# a change\n"))
        assert (source_digest(tree) != source_digest(ROOT)) is changes
    finally:
        path.write_bytes(original)


def test_a_module_a_function_imports_is_in_the_closure(tree: Path) -> None:
    """An import inside a function counts, and so does a new module evaluation starts to import."""
    closure = import_closure(tree)
    assert "baselines.learning.train" not in closure
    evaluate = tree / "baselines" / "evaluate.py"
    original = evaluate.read_text()
    try:
        evaluate.write_text(original + "\n\ndef _late() -> None:\n    from baselines.learning import train  # noqa\n")
        assert "baselines.learning.train" in import_closure(tree)
        assert source_digest(tree) != source_digest(ROOT)
    finally:
        evaluate.write_text(original)


_IMPORTED = """
import json, sys
from pathlib import Path

import gymnasium as gym
from stable_baselines3 import SAC

from baselines.jobs import PolicySpec, make_job, run_job

zip_path = Path(sys.argv[1]) / "agent.zip"
SAC("MlpPolicy", gym.make("PumaTrackingOuterLoop-v0", action_repeat=10), policy_kwargs={"net_arch": [8]},
    seed=0, device="cpu").save(zip_path)
before = {m for m in sys.modules}
specs = {
    "classical": PolicySpec.classical("dob-ctc"),
    "model": PolicySpec.model(sys.argv[2]),
    "sb3-zip": PolicySpec.external(str(zip_path)),
    "factory": PolicySpec.external("tests.external_policies:make_ctc"),
}
kwargs = {"sb3-zip": {"action_repeat": 10}}
for kind, spec in specs.items():
    run_job(make_job(spec, "paper-tracking", 0, env_kwargs=kwargs.get(kind)))
ours = sorted(m for m in sys.modules if m.split(".")[0] in ("puma_envs", "controllers", "baselines"))
print(json.dumps(ours))
"""


def test_every_module_an_evaluation_imports_is_in_the_digest(tmp_path: Path) -> None:
    """Episodes of a law, a student's model directory, an SB3 zip and a factory import only modules in the closure."""
    done = subprocess.run(
        [sys.executable, "-c", _IMPORTED, str(tmp_path), str(STUDENT)],
        capture_output=True,
        text=True,
        cwd=ROOT,
        check=False,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    imported = set(json.loads(done.stdout.strip().splitlines()[-1]))
    assert {"baselines.learning.learned", "baselines.learning.external", "controllers.observer"} <= imported
    assert imported <= set(import_closure(ROOT))


def test_the_same_model_in_two_checkouts_gives_the_same_keys(tmp_path: Path) -> None:
    """A model directory copied to two places gives equal job keys; its path is in neither job."""
    a, b = tmp_path / "one" / "models" / STUDENT.name, tmp_path / "two" / "deeper" / STUDENT.name
    for place in (a, b):
        shutil.copytree(STUDENT, place)
    jobs = [make_job(PolicySpec.model(place), "robustness", 1000) for place in (a, b)]
    assert jobs[0].key == jobs[1].key
    assert jobs[0].to_json()["policy"]["name"] == STUDENT.name
    assert str(tmp_path) not in json.dumps(jobs[0].to_json())
    # The content still counts: another model under the same name is another job.
    manifest = json.loads((b / "manifest.json").read_text())
    manifest["content_sha256"] = "0" * 64
    (b / "manifest.json").write_text(json.dumps(manifest))
    assert make_job(PolicySpec.model(b), "robustness", 1000).key != jobs[0].key
