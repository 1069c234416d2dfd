"""``lcla-demo``: the main job on the embedded defaults, small enough for a 2-core CPU.

Drives the robot with a scripted controller in Room A (one episode per goal in a fixed order), prints
episode statistics, and writes the egocentric frames as MP4 plus top-down PNGs of the paths for Room A
and Room B under ``--output_dir``.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path


@dataclass
class DemoConfig:
    output_dir: Path = Path("outputs/demo")  # everything the demo writes goes here
    room: str = "room_a"
    episodes: int = 6  # scripted episodes to drive (goals in spec order)
    video_episodes: int = 2  # how many of them go into the MP4
    seed: int = 0


def drive_scripted(room: str, episodes: int, seed: int, keep_frames: int = 0):
    import numpy as np

    from .sim import make_env
    from .sim.controllers import heading_controller

    env = make_env(room)
    goals = env.spec_room.goal_names
    rows, paths, goal_positions, frames = [], [], [], []
    for ep in range(episodes):
        obs, info = env.reset(seed=seed + ep, options={"goal": goals[ep % len(goals)]})
        path = [env.robot_pose()[:2]]
        ret = 0.0
        while True:
            if ep < keep_frames:
                frames.append(env.render())
            obs, reward, terminated, truncated, step_info = env.step(heading_controller(obs))
            ret += reward
            path.append(env.robot_pose()[:2])
            if terminated or truncated:
                break
        outcome = "success" if step_info["is_success"] else "collision" if step_info["collision"] else "timeout"
        rows.append({
            "episode": ep, "goal": info["goal"], "outcome": outcome, "steps": step_info["episode_steps"],
            "return": round(ret, 3), "path_length": round(step_info["path_length"], 3),
            "shortest_path_length": round(step_info["shortest_path_length"], 3), "spl": round(step_info["spl"], 3),
        })
        paths.append(np.array(path))
        goal_positions.append(env.goal_position.copy())
    return env, rows, paths, goal_positions, frames


def main(argv: list[str] | None = None) -> None:
    import draccus

    cfg = draccus.parse(config_class=DemoConfig, args=argv)
    from .sim.topdown import save_top_down
    from .video import write_mp4

    out = Path(cfg.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    env, rows, paths, goals, frames = drive_scripted(cfg.room, cfg.episodes, cfg.seed, cfg.video_episodes)
    print(f"{'ep':>3} {'goal':<18} {'outcome':<10} {'steps':>5} {'return':>8} {'path':>6} {'geodesic':>8} {'SPL':>5}")
    for r in rows:
        print(f"{r['episode']:>3} {r['goal']:<18} {r['outcome']:<10} {r['steps']:>5} {r['return']:>8.2f} "
              f"{r['path_length']:>6.2f} {r['shortest_path_length']:>8.2f} {r['spl']:>5.2f}")
    sr = sum(r["outcome"] == "success" for r in rows) / len(rows)
    print(f"scripted controller (no obstacle avoidance): success rate {sr:.0%}, "
          f"mean SPL {sum(r['spl'] for r in rows) / len(rows):.3f}")
    video = write_mp4(out / f"{cfg.room}_ego.mp4", frames, fps=env.metadata["render_fps"])
    top = save_top_down(out / f"{cfg.room}_top_down.png", env.spec_room, env.map, paths, goals,
                        env.config.success_distance)
    (out / "episodes.json").write_text(json.dumps(rows, indent=2))
    print(f"wrote {video} ({len(frames)} frames), {top}, {out / 'episodes.json'}")
    from .sim import make_env

    for room in ("room_a", "room_b"):
        if room != cfg.room:
            other = make_env(room)
            print(f"wrote {save_top_down(out / f'{room}_top_down.png', other.spec_room, other.map)}")
    print(f"demo finished in {time.perf_counter() - t0:.1f} s")


if __name__ == "__main__":
    main()
