"""``puma-bench video``: an episode as an MP4 or GIF, optionally two policies side by side on the same episode.

Frames are the env's ``rgb_array`` renders (:mod:`puma_envs.render`: the arm on
its ceiling mount, the reference as a translucent ghost), sampled on a fixed
time grid whatever each policy's rate, and labelled with the policy's name and
the time. Two policies run the same (scenario, seed), so their panels show the
same reference and the same disturbances at the same instant.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from baselines.bench.compare import ENV_ID

VIDEO_FORMATS = (".gif", ".mp4")
"""Output formats, by file suffix: GIF through Pillow, MP4 through imageio's ffmpeg."""

DEFAULT_FPS = 25


def policy_and_env(
    spec: str, scenario: str, ghost: bool = True, env_kwargs: dict[str, Any] | None = None
) -> tuple[Any, gym.Env, str]:
    """A policy, the rendering env it acts in, and its label.

    Args:
        spec: A registered controller name (:data:`~controllers.registry.CONTROLLER_NAMES`)
            or any spec :func:`baselines.sources.spec_kind` accepts.
        scenario: Scenario name.
        ghost: Draw the reference ghost.
        env_kwargs: ``gym.make`` keyword arguments for a controller's, a factory's or a bare
            SB3 zip's env (a model directory or a zoo run brings its training-time env).

    Raises:
        ValueError: If the spec is neither (the message lists what is accepted).
    """
    from baselines.sources import source_of

    render: dict[str, Any] = {"render_mode": "rgb_array", "render_ghost": ghost}
    source = source_of(spec)
    label = source.default_label
    policy = source.build(ENV_ID, dict(env_kwargs or {}), scenario, label)
    # A learned policy brings its own env (training-time kwargs and wrappers); a law or a factory acts in ENV_ID.
    make_env = getattr(policy, "make_env", None)
    if make_env is not None:
        return policy, make_env(scenario, **render), getattr(policy, "name", label)
    return policy, gym.make(ENV_ID, scenario=scenario, **{**(env_kwargs or {}), **render}), label


def _label(frame: np.ndarray, text: str) -> np.ndarray:
    from PIL import Image, ImageDraw

    image = Image.fromarray(frame)
    draw = ImageDraw.Draw(image)
    draw.rectangle([0, 0, image.width, 18], fill=(255, 255, 255))
    draw.text((6, 3), text, fill=(20, 20, 20))
    return np.asarray(image)


def episode_frames(
    specs: Sequence[str],
    scenario: str,
    seed: int = 0,
    fps: int = DEFAULT_FPS,
    ghost: bool = True,
    env_kwargs: dict[str, Any] | None = None,
) -> list[np.ndarray]:
    """Frames of one episode per policy, side by side, every 1/fps s of simulated time.

    Raises:
        ValueError: If a spec, the fps or the number of policies is not allowed.
    """
    if not 1 <= len(specs) <= 2:
        raise ValueError(f"give one policy, or two to compare side by side; got {len(specs)}")
    if isinstance(fps, bool) or not isinstance(fps, int) or not 1 <= fps <= 100:
        raise ValueError(f"fps must be an integer in [1, 100], got {fps!r}")
    runs: list[tuple[Any, gym.Env, str]] = []
    try:
        for spec in specs:
            runs.append(policy_and_env(spec, scenario, ghost, env_kwargs))
        states = []
        for _policy, env, _ in runs:
            obs, _ = env.reset(seed=seed)
            states.append({"obs": obs, "state": None, "start": True, "done": False, "frame": None, "drawn": False})
        period = 1.0 / fps
        frames: list[np.ndarray] = []
        t_next = 0.0
        while not all(s["done"] for s in states):
            panels = []
            for (policy, env, label), s in zip(runs, states, strict=True):
                base: Any = env.unwrapped
                # Step this policy up to the frame time (its own rate), then draw it.
                while not s["done"] and base.time < t_next - 1e-12:
                    action, s["state"] = policy.predict(
                        s["obs"], state=s["state"], episode_start=np.array([s["start"]]), deterministic=True
                    )
                    s["start"] = False
                    s["obs"], _, terminated, truncated, _ = env.step(action)
                    s["done"] = terminated or truncated
                if not s["drawn"]:  # a finished episode keeps its last frame
                    s["frame"] = _label(env.render(), f"{label}   t = {base.time:.2f} s")  # type: ignore[arg-type]
                    s["drawn"] = s["done"]
                panels.append(s["frame"])
            frames.append(np.hstack(panels))
            t_next += period
        return frames
    finally:
        for _, env, _ in runs:
            env.close()


def write_video(frames: Sequence[np.ndarray], path: str | Path, fps: int = DEFAULT_FPS) -> Path:
    """Write frames as a GIF (Pillow) or an MP4 (imageio with ffmpeg), by the file's suffix.

    Raises:
        ValueError: If the suffix is not one of :data:`VIDEO_FORMATS` or there are no frames.
    """
    path = Path(path)
    if path.suffix not in VIDEO_FORMATS:
        raise ValueError(f"video file must end in one of {VIDEO_FORMATS}, got {path.name!r}")
    if not frames:
        raise ValueError("no frames to write")
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix == ".gif":
        from PIL import Image

        images = [Image.fromarray(f) for f in frames]
        images[0].save(path, save_all=True, append_images=images[1:], duration=round(1000 / fps), loop=0)
    else:
        import imageio.v2 as imageio

        imageio.mimwrite(path, list(frames), fps=fps, codec="libx264", quality=7, macro_block_size=8)
    return path
