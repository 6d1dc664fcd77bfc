"""Play a saved run's greedy policy on Gymnasium's own environment (terminal, GIF or MP4).

Frames come from Gymnasium's own renderer (`render_mode="rgb_array"`, headless through
`SDL_VIDEODRIVER=dummy`); MP4 needs imageio's ffmpeg plugin (`pip install 'qlearn[video]'`).
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any, Callable

from qlearn.errors import QlearnError


def gymnasium_env(loaded, render_mode: str):
    """Gymnasium's env of the run's id and options, rendering in `render_mode`."""
    import gymnasium

    from qlearn.envs.algorithmic import AlgorithmicEnv
    from qlearn.envs.minatar.game import MinAtarGame

    spec = loaded.env.spec
    # gym's algorithmic tasks: qlearn's own Gymnasium face; MinAtar: the minatar package's env
    if isinstance(loaded.env, (AlgorithmicEnv, MinAtarGame)):
        from qlearn.envs import to_gymnasium

        return to_gymnasium(loaded.env, render_mode=render_mode)
    try:
        return gymnasium.make(spec.id, render_mode=render_mode, **spec.kwargs)
    except gymnasium.error.DependencyNotInstalled as error:
        raise QlearnError(f"Rendering {spec.id} as {render_mode} needs pygame ({error}); "
                          "pip install 'gymnasium[toy-text]'.") from None


def play(run, episodes: int = 1, lane: int = 0, seed: int = 0, delay: float = 0.3, max_steps: int | None = None,
         gif: Path | None = None, show: Callable[[str], Any] | None = print, mp4: Path | None = None,
         network=None) -> dict[str, Any]:
    """Play `episodes` greedy episodes of lane `lane`; print ANSI frames, or write a GIF or an MP4.

    Args:
        max_steps: cut an episode after this many steps (None: the env's own time limit, or 1000).
        network: the run's network when it was the user's own (see `qlearn.load`).

    Returns a summary: per-episode return and length, and the GIF / MP4 path.
    """
    from qlearn.runs.contents import load

    if gif is not None and mp4 is not None:
        raise QlearnError("Give --gif or --mp4, not both.")
    if mp4 is not None:
        _check_ffmpeg()
    loaded = load(run, network=network)
    if max_steps is None:
        max_steps = loaded.env.spec.max_steps or 1000
    video = gif if gif is not None else mp4
    if not 0 <= lane < loaded.agent_states_count():
        raise QlearnError(f"--lane {lane} is out of range; this run has lanes 0 to {loaded.agent_states_count() - 1}.")
    if episodes < 1:
        raise QlearnError(f"--episodes must be at least 1, got {episodes}.")
    if video is not None:
        os.environ.setdefault("SDL_VIDEODRIVER", "dummy")  # headless pygame
    env = gymnasium_env(loaded, "rgb_array" if video is not None else _text_mode(loaded))
    frames, results = [], []
    for episode in range(episodes):
        obs, _ = env.reset(seed=seed + episode)
        total, length, done = 0.0, 0, False
        _show_frame(env, frames, show, video, f"episode {episode + 1}, start", obs)
        while not done and length < max_steps:
            action = loaded.act(obs, lane=lane, seed=seed * 100_003 + length)
            obs, reward, terminated, truncated, _ = env.step(action)
            total, length, done = total + float(reward), length + 1, terminated or truncated
            _show_frame(env, frames, show, video, f"episode {episode + 1}, step {length}, reward {reward:+g}, return {total:+g}", obs)
            if delay:
                time.sleep(delay)
        results.append({"return": total, "length": length, "terminated": bool(terminated)})
    env.close()
    if video is not None:
        _write_video(Path(video), frames, fps=env.metadata.get("render_fps") or 4, gif=gif is not None)
        if show:
            show(f"Wrote {len(frames)} frames to {video}")
    return {"run_dir": str(run), "lane": lane, "episodes": results, "gif": None if gif is None else str(gif),
            "mp4": None if mp4 is None else str(mp4)}


def _text_mode(loaded) -> str | None:
    """"ansi" for the envs that draw themselves as text (the toy-text grids); the others (classic
    control, Blackjack, most host envs) only render pictures, so the terminal shows the
    observation per step instead (None: no rendering)."""
    env = gymnasium_env(loaded, render_mode=None)  # the run's own face (algorithmic tasks: qlearn's)
    modes = env.metadata.get("render_modes") or []
    env.close()
    return "ansi" if "ansi" in modes else None


def _check_ffmpeg() -> None:
    try:
        import imageio_ffmpeg  # noqa: F401
    except ImportError:
        raise QlearnError("Writing MP4 needs imageio's ffmpeg plugin; pip install 'qlearn[video]' "
                          "(imageio-ffmpeg), or write a --gif instead.") from None


def _write_video(path: Path, frames: list, fps: float, gif: bool) -> None:
    """The frames as an animated GIF (a frame every 1/fps s, looping) or an H.264 MP4."""
    import imageio.v2 as imageio

    path.parent.mkdir(parents=True, exist_ok=True)
    if gif:
        imageio.mimsave(path, frames, duration=1.0 / fps, loop=0)
    else:
        imageio.mimsave(path, frames, fps=fps, macro_block_size=1)


def _show_frame(env, frames: list, show, video, caption: str, obs) -> None:
    if video is not None:
        frames.append(env.render())
    elif show is not None:
        frame = env.render() if env.render_mode == "ansi" else f"observation {obs}"
        show(f"{frame}\n{caption}")
