"""Vision throughput: camera frames rendered and mapped to states per second, one core.

A frame is one robot's 80x60 view (the default ``CameraParams``): render it with
OpenCV, segment ball and goal by colour, measure them and classify. The paper
did this at video rate, 30 frames/s (6.2: 33 ms per step on a MaxVideo 200).
``VisionMapper.map`` measures up to 64 rendered images at once
(``VisionMapper.measure_rendered``); ``VisionMapper.measure`` is the same
measurement on one image through a full RGB -> HSV conversion.

Prints, one line each:

``bench_vision fps=X ratio_to_30fps=Y wall_fps=W fields=N size=80x60 threads=1``
    ``VisionMapper.map`` on N fields per call (the per-field Python loop of rendering,
    the batch's measurement, one ``classify``), frames = N x calls. ``fps`` counts
    the process's CPU time (one core's throughput, whatever else runs on the
    machine), ``wall_fps`` the wall clock;
``bench_vision_single fps=X ratio_to_30fps=Y wall_fps=W``
    the same with one field per call (a single ``LemSoccer-v0`` environment: the
    batch's one ``classify`` then costs as much as the image work);
``bench_vision_render fps=X`` and ``bench_vision_measure fps=X``
    the two halves on their own: ``Camera.render`` image by image, and
    ``VisionMapper.measure_rendered`` on batches of N images;
``bench_vision_measure_image fps=X``
    ``VisionMapper.measure`` image by image (the HSV pipeline, as the dashboard uses it);
``bench_vision target_fps=20000 met=true|false``.

Poses come from ``core.sim.starts.sample_focused`` (half of them see the goal, half the
ball), so the images are not empty.

    python benchmarks/bench_vision.py
    python benchmarks/bench_vision.py --fields 256 --seconds 3
"""
from __future__ import annotations

import argparse
import time
from types import SimpleNamespace

import numpy as np

PAPER_FPS = 30.0
TARGET_FPS = 20000.0


def _rate(fn, frames_per_call: int, seconds: float, rounds: int = 3) -> tuple[float, float]:
    """(frames per CPU second of this process, frames per wall-clock second): the best
    of a few timed rounds. On a shared machine the wall clock also counts the time the
    process waited for a core; the CPU clock counts only its own work on one core."""
    fn()  # warm up
    best_cpu = best_wall = 0.0
    for _ in range(rounds):
        calls, t0, c0 = 0, time.perf_counter(), time.process_time()
        while True:
            fn()
            calls += 1
            dt = time.perf_counter() - t0
            if dt >= seconds / rounds:
                break
        dc = max(time.process_time() - c0, 1e-9)
        best_cpu = max(best_cpu, calls * frames_per_call / dc)
        best_wall = max(best_wall, calls * frames_per_call / dt)
    return best_cpu, best_wall


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--fields", type=int, default=64, help="fields per map call (default 64)")
    p.add_argument("--seconds", type=float, default=2.0, help="time per measurement (default 2)")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()

    import cv2

    from core.params import Params
    from core.perception.vision import VisionMapper
    from core.sim.starts import sample_focused

    cv2.setNumThreads(1)
    params = Params()
    cam = params.camera
    n = args.fields
    batches = 16
    robot, theta, ball = sample_focused(np.random.default_rng(args.seed), n * batches, params)
    # the mapper reads only the pose arrays of a world: stand-ins, so no physics is timed
    worlds = [SimpleNamespace(n=n, robot_xy=robot[k * n:(k + 1) * n], robot_theta=theta[k * n:(k + 1) * n],
                              ball_xy=ball[k * n:(k + 1) * n]) for k in range(batches)]
    mapper = VisionMapper(n, params)
    mapper.reset(worlds[0], np.arange(n))
    it = iter(range(1 << 62))

    def batch():
        mapper.map(worlds[next(it) % batches])

    fps, wall = _rate(batch, n, args.seconds)
    print(f"bench_vision fps={fps:.0f} ratio_to_30fps={fps / PAPER_FPS:.0f} wall_fps={wall:.0f} fields={n} "
          f"size={cam.width}x{cam.height_px} threads={cv2.getNumThreads()}")

    single = VisionMapper(1, params)
    ones = [SimpleNamespace(n=1, robot_xy=robot[i:i + 1], robot_theta=theta[i:i + 1], ball_xy=ball[i:i + 1])
            for i in range(256)]
    single.reset(ones[0], [0])

    def one():
        single.map(ones[next(it) % 256])

    fps1, wall1 = _rate(one, 1, args.seconds)
    print(f"bench_vision_single fps={fps1:.0f} ratio_to_30fps={fps1 / PAPER_FPS:.0f} wall_fps={wall1:.0f}")

    camera = mapper.camera
    rl, tl, bl = robot.tolist(), theta.tolist(), ball.tolist()
    img = np.empty((cam.height_px, cam.width, 3), np.uint8)
    m = len(rl)

    def render():
        for i in range(0, m, 8):
            camera.render(rl[i], tl[i], bl[i], img)

    print(f"bench_vision_render fps={_rate(render, len(range(0, m, 8)), args.seconds / 2)[0]:.0f}")
    images = [camera.render(rl[i], tl[i], bl[i]) for i in range(512)]
    batches = [np.stack(images[i:i + n]) for i in range(0, len(images) - n + 1, n)]

    def measure():
        for b in batches:
            mapper.measure_rendered(b)

    print(f"bench_vision_measure fps={_rate(measure, n * len(batches), args.seconds / 2)[0]:.0f}")

    def measure_image():
        for im in images:
            mapper.measure(im)

    print(f"bench_vision_measure_image fps={_rate(measure_image, len(images), args.seconds / 2)[0]:.0f}")
    print(f"bench_vision target_fps={TARGET_FPS:.0f} met={'true' if fps >= TARGET_FPS else 'false'}")


if __name__ == "__main__":
    main()
