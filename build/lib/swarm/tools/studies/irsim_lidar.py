"""ir-sim's Lidar2D on the diamond_lidar scene, for `swarm bench raycast --irsim-python PY`.

Runs under a Python that has ir-sim installed (it is not a dependency of
this project): `python3 -m venv /tmp/irsim && /tmp/irsim/bin/pip install ir-sim`.
Prints one JSON line: rays/s of whole ir-sim steps with the lidars, and of
the same steps without them, so the lidar's own share can be told apart.
"""

import json
import sys
import tempfile
import time
from pathlib import Path

SCENE = """
world: {{height: 40, width: 60, step_time: 0.1, sample_time: 0.1, offset: [-30, -20], collision_mode: 'unobstructed'}}
robot:
  - number: {n}
    distribution: {{name: 'random', range_low: [{x0}, {y0}, 0], range_high: [0, {y1}, 0]}}
    kinematics: {{name: 'omni'}}
    shape: {{name: 'circle', radius: 0.18}}
    {sensors}
obstacle:
  - shape: {{name: 'polygon', vertices: [[10, -1.5], [11.5, 0], [10, 1.5], [8.5, 0]]}}
"""
LIDAR = "sensors: [{type: 'lidar2d', range_min: 0.02, range_max: 4, angle_range: 6.2832, number: 1000}]"


def steps_per_s(n: int, with_lidar: bool, steps: int) -> float:
    import irsim
    side = (0.8 * n) ** 0.5
    text = SCENE.format(n=n, x0=-side, y0=-side / 2, y1=side / 2, sensors=LIDAR if with_lidar else "")
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "scene.yaml"
        path.write_text(text)
        env = irsim.make(str(path), display=False, save_ani=False, log_level="ERROR")
        env.step()
        start = time.perf_counter()
        for _ in range(steps):
            env.step()
        return steps / (time.perf_counter() - start)


if __name__ == "__main__":
    n = int(sys.argv[1])
    steps = int(sys.argv[2]) if len(sys.argv) > 2 else 3
    with_rate = steps_per_s(n, True, steps)
    without = steps_per_s(n, False, steps)
    lidar_s = 1 / with_rate - 1 / without
    print(json.dumps({"robots": n, "beams": 1000, "steps_per_s": with_rate, "steps_per_s_without_lidar": without,
                      "lidar_rays_per_s": n * 1000 / lidar_s if lidar_s > 0 else None}))
