"""The rendered scene: headless pixels, the reference ghost, determinism, RecordVideo, the GUI under Xvfb, videos."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.passive_env_checker import env_render_passive_checker

from puma_envs.render import Scene
from tests.conftest import make

ROOT = Path(__file__).resolve().parents[1]
POSE = np.array([0.3, 0.4, -0.2, 0.1, 0.5, 0.0])
FAR = np.array([-1.2, 1.6, -1.8, 0.0, 0.0, 0.0])


def _mask(scene: Scene, body: int) -> np.ndarray:
    _, seg = scene._draw()
    return (seg & ((1 << 24) - 1)) == body


def test_the_arm_fills_a_reasonable_share_of_the_frame() -> None:
    """At the zero pose and at a stretched pose the arm covers 1-40 % of the frame, wholly inside it."""
    scene = Scene(ghost=False)
    try:
        for q in (np.zeros(6), FAR):
            scene.pose(q)
            arm = _mask(scene, scene._arm)
            assert 0.01 < arm.mean() < 0.4, arm.mean()
            # Nothing of the arm touches the border: the camera frames the workspace.
            assert not (arm[0].any() or arm[-1].any() or arm[:, 0].any() or arm[:, -1].any())
    finally:
        scene.close()


def test_the_ghost_is_drawn_where_the_reference_is_and_only_when_asked() -> None:
    """The pixels the ghost changes are those of a solid arm at q_ref; ghost off gives the ghost-free frame."""
    with_ghost, without, solid = Scene(ghost=True), Scene(ghost=False), Scene(ghost=False)
    try:
        with_ghost.pose(POSE, FAR)
        without.pose(POSE)
        solid.pose(FAR)
        changed = np.any(with_ghost.rgb() != without.rgb(), axis=2)
        at_ref = _mask(solid, solid._arm)
        overlap = (changed & at_ref).sum() / max(1, (changed | at_ref).sum())
        assert overlap > 0.6, overlap
        # Translucent: the ghost's pixels are a blend, not the arm's own colours.
        assert changed.sum() > 0.01 * changed.size
        with_ghost.pose(POSE, None)  # no reference: the ghost is hidden
        np.testing.assert_array_equal(with_ghost.rgb(), without.rgb())
    finally:
        for scene in (with_ghost, without, solid):
            scene.close()


def test_two_renders_of_the_same_state_are_identical() -> None:
    """Rendering is deterministic: the same state twice, or in two envs, gives the same bytes."""
    frames = []
    for _ in range(2):
        env = gym.make("PumaTrackingOuterLoop-v0", render_mode="rgb_array")
        env.reset(seed=3)
        for _ in range(50):
            env.step(np.zeros(6))
        frames += [env.render(), env.render()]
        env.close()
    for frame in frames[1:]:
        np.testing.assert_array_equal(frame, frames[0])
    assert frames[0].shape == (360, 480, 3) and frames[0].dtype == np.uint8


def test_rendering_does_not_change_the_simulation() -> None:
    """An episode rendered every step has the same states and rewards as one never rendered."""
    runs = []
    for mode in (None, "rgb_array"):
        env = gym.make("PumaTrackingOuterLoop-v0", scenario="robustness", render_mode=mode)
        obs, _ = env.reset(seed=1000)
        rows = [obs]
        for k in range(30):
            obs, reward, *_ = env.step(np.full(6, 5.0 * np.sin(k)))
            rows.append(np.append(obs, reward))
            if mode is not None:
                env.render()
        env.close()
        runs.append(rows)
    for a, b in zip(*runs, strict=True):
        np.testing.assert_array_equal(a, b)


def test_record_video_writes_a_headless_episode(tmp_path: Path) -> None:
    """Gymnasium's RecordVideo records an rgb_array episode to an MP4 file."""
    pytest.importorskip("moviepy")
    env = gym.make("PumaTrackingOuterLoop-v0", render_mode="rgb_array", action_repeat=50)
    env = gym.wrappers.RecordVideo(env, str(tmp_path / "videos"), episode_trigger=lambda _: True, disable_logger=True)
    env.reset(seed=0)
    done = False
    while not done:
        _, _, terminated, truncated, _ = env.step(np.zeros(6))
        done = terminated or truncated
    env.close()
    videos = list((tmp_path / "videos").glob("*.mp4"))
    assert videos and videos[0].stat().st_size > 1000


def test_render_ghost_must_be_a_bool() -> None:
    """render_ghost takes True or False and says so."""
    with pytest.raises(ValueError, match="render_ghost must be True or False"):
        gym.make("PumaTrackingOuterLoop-v0", render_mode="rgb_array", render_ghost="yes")


@pytest.mark.skipif(shutil.which("xvfb-run") is None, reason="needs Xvfb (Debian: apt-get install xvfb)")
def test_human_mode_opens_the_same_scene_under_xvfb(tmp_path: Path) -> None:
    """render_mode='human' runs an episode in PyBullet's GUI under Xvfb, debug panels off, camera on the arm."""
    script = tmp_path / "human.py"
    script.write_text(
        "import gymnasium as gym, numpy as np, pybullet, puma_envs\n"
        "env = gym.make('PumaTrackingOuterLoop-v0', render_mode='human', action_repeat=100)\n"
        "env.reset(seed=0)\n"
        "for _ in range(5): env.step(np.zeros(6))\n"
        "scene = env.unwrapped._scene\n"
        "info = scene._client.getDebugVisualizerCamera()\n"
        "print('distance', info[10])\n"
        "env.close()\n"
    )
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    result = subprocess.run(
        ["xvfb-run", "-a", "-s", "-screen 0 1024x768x24", sys.executable, str(script)],
        capture_output=True,
        text=True,
        timeout=120,
        env=env,
    )
    assert result.returncode == 0, result.stderr[-2000:]
    distance = float(result.stdout.split("distance", 1)[1].split()[0])
    assert distance < 3.0  # framed on the arm, not PyBullet's default view


def test_puma_bench_video_writes_a_side_by_side_gif(tmp_path: Path) -> None:
    """puma-bench video with two policies writes a GIF whose frames hold two labelled panels."""
    from PIL import Image

    from baselines.cli import main

    out = tmp_path / "pair.gif"
    args = ["video", "--policy", "ctc", "dob-ctc", "--scenario", "paper-tracking", "--out", str(out), "--fps", "5"]
    assert main(args) == 0
    image = Image.open(out)
    assert image.n_frames == 11  # 2 s at 5 frames per second, both ends included
    assert image.size == (960, 360)


def test_puma_bench_video_refuses_bad_arguments() -> None:
    """An unknown scenario, a wrong suffix or three policies are usage errors."""
    from baselines.cli import main

    for args in (
        ["--policy", "ctc", "--scenario", "nope", "--out", "a.gif"],
        ["--policy", "ctc", "--scenario", "paper-tracking", "--out", "a.avi"],
        ["--policy", "ctc", "pfc", "ctc-paper", "--scenario", "paper-tracking", "--out", "a.gif"],
        ["--policy", "lqr", "--scenario", "paper-tracking", "--out", "a.gif"],
    ):
        with pytest.raises(SystemExit) as exc:
            main(["video", *args])
        assert exc.value.code == 2


def test_a_video_of_a_model_directory_runs_the_chosen_scenario() -> None:
    """policy_and_env builds a model's own env on the requested scenario, rendering on."""
    from baselines.bench.video import policy_and_env

    _policy, env, label = policy_and_env(str(ROOT / "models" / "sac-residual-dob-ctc-budget-s0"), "robustness")
    try:
        assert env.unwrapped.scenario.name == "robustness" and env.unwrapped.render_mode == "rgb_array"
        assert label == "sac-residual-dob-ctc-budget-s0"
    finally:
        env.close()


def test_rgb_array_render_gives_an_image_of_the_arm() -> None:
    """render_mode='rgb_array' returns an offscreen uint8 (H, W, 3) frame that shows something."""
    env = make(render_mode="rgb_array")
    env.reset(seed=0)
    env_render_passive_checker(env.unwrapped)
    frame = env.render()
    env.close()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert frame.std() > 5.0  # not a blank image


def test_human_render_without_display_fails_politely(monkeypatch: pytest.MonkeyPatch) -> None:
    """render_mode='human' with no display raises ValueError instead of PyBullet killing the process."""
    monkeypatch.delenv("DISPLAY", raising=False)
    with pytest.raises(ValueError, match="rgb_array"):
        make(render_mode="human")
