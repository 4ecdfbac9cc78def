"""The pictures of a scenario page, drawn at build time by the project's own renderer.

Each scenario gets an animated GIF of its best analytic law and a still of ``random`` (the
same seeded start), rendered with :class:`swarm_marl.render.SwarmRenderer` from the engine's
state, small enough (a few dozen frames of 320 px) that a docs build stays short.
"""

from __future__ import annotations

import io
import warnings

import numpy as np

__all__ = ["BEST_LAW", "EPISODE", "best_law", "episode_gif", "random_still"]

#: the analytic law each scenario's GIF shows (the best of the thesis' laws on that task)
BEST_LAW = {
    "aggregation": "local_aggregation",
    "obstacles": "saturated_aggregation",
    "path_following": "swarm_path_following",
    "rendezvous": "consensus_rendezvous",
}

#: (steps, steps between frames) of each GIF (21 frames); a scenario not listed gets 200, 10
EPISODE = {
    "aggregation": (200, 10),
    "obstacles": (560, 28),
    "path_following": (400, 20),
    "rendezvous": (200, 10),
}
_DEFAULT_EPISODE = (200, 10)
SIZE_PX = 320
SEED = 0


def best_law(name: str, env) -> str | None:
    """The law shown for scenario ``name``: its entry in :data:`BEST_LAW`, else the first
    baseline that runs on ``env`` without a warning (a new scenario gets one by itself)."""
    import baselines

    if name in BEST_LAW:
        return BEST_LAW[name]
    for law in baselines.names():
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            try:
                baselines.make(law, env)
            except Exception:  # noqa: BLE001 - a law that cannot run here is not a candidate
                continue
        return law
    return None


def _frames(name: str, policy: str, steps: int, every: int) -> list[np.ndarray]:
    import swarm_marl
    from swarm_marl.render import SwarmRenderer

    env = swarm_marl.parallel_env(name, max_cycles=steps)
    obs, _ = env.reset(seed=SEED)
    if policy == "random":
        rng = np.random.default_rng(SEED)

        def act(o):
            return {a: env.action_space(a).low + (env.action_space(a).high - env.action_space(a).low)
                    * rng.random(env.action_space(a).shape, dtype=np.float32) for a in o}
    else:
        import baselines

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # a law that approximates says so in the page text
            act = baselines.make(policy, env).act
    renderer = SwarmRenderer(env.scenario, size_px=SIZE_PX)
    engine = env.engine
    frames = [renderer.draw(engine.state, engine.graph)]
    t = 0
    while env.agents and t < steps:
        obs, *_ = env.step(act({a: obs[a] for a in env.agents}))
        t += 1
        if t % every == 0:
            frames.append(renderer.draw(engine.state, engine.graph))
    renderer.close()
    env.close()
    return frames


def episode_gif(name: str, policy: str) -> bytes:
    """An animated GIF of one seeded episode of ``name`` under ``policy``."""
    from PIL import Image

    steps, every = EPISODE.get(name, _DEFAULT_EPISODE)
    images = [Image.fromarray(f) for f in _frames(name, policy, steps, every)]
    buf = io.BytesIO()
    images[0].save(buf, format="GIF", save_all=True, append_images=images[1:], duration=150, loop=0)
    return buf.getvalue()


def random_still(name: str) -> bytes:
    """A PNG of ``random`` on ``name`` from the same start, after as many steps as the GIF."""
    from PIL import Image

    steps, _ = EPISODE.get(name, _DEFAULT_EPISODE)
    frame = _frames(name, "random", steps, steps)[-1]
    buf = io.BytesIO()
    Image.fromarray(frame).save(buf, format="PNG", optimize=True)
    return buf.getvalue()


def main(argv: list[str] | None = None) -> None:
    """Write the README's picture: ``python -m tools.docs_site.media [PATH]`` (default
    ``docs/assets/aggregation.gif``), the same GIF as the site's ``aggregation`` page."""
    import sys
    from pathlib import Path

    argv = sys.argv[1:] if argv is None else argv
    default = Path(__file__).resolve().parents[2] / "docs" / "assets" / "aggregation.gif"
    path = Path(argv[0]) if argv else default
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(episode_gif("aggregation", BEST_LAW["aggregation"]))
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
