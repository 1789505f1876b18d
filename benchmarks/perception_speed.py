"""NEUPRO perception speed: from rendered views to rule values and explanations, per frame.

Frames are rendered once (rendering is not timed); then ``model.predict(frames)`` (detection,
geometry and pair features, the predicate heads, the reasoner and the explanations) is timed for
one frame and for a batch of 8, on scenes of the scene env with up to ``--objects`` instances
(a sampled scene filled up with library objects on the table), and split into its stages.
Training throughput is the frames per second of ``train_model`` epochs on ``--data`` (cached
features, as training runs). Medians of ``--repeats`` calls after a warm-up; wall clock and this
process's CPU time (the figure to trust on a shared machine), with the machine's load averages
(1, 5, 15 min) before and after the run.

    python benchmarks/perception_speed.py [--model default] [--data DIR] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")


def timed(fn, repeats: int) -> dict[str, float]:
    """Median wall and CPU milliseconds of ``fn()`` after one warm-up call."""
    fn()
    wall, cpu = [], []
    for _ in range(repeats):
        start, start_cpu = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - start)
        cpu.append(time.process_time() - start_cpu)
    return {"wall": 1e3 * statistics.median(wall), "cpu": 1e3 * statistics.median(cpu)}


def render_frames(model, objects: int, count: int, seed: int):
    """``count`` frames of sampled scenes, each filled up to ``objects`` instances."""
    import numpy as np

    from neupro_gym.envs import TASKS, make_scene_env, sample_scene
    from neupro_gym.perception.frames import frame_from_env

    spec = model.view_spec
    env = make_scene_env(cameras=spec.cameras, size=spec.size, seed=seed)
    rng = np.random.default_rng(seed)
    spots = [(x, y) for x in (-0.22, -0.08, 0.06, 0.2) for y in (-0.3, -0.1, 0.1, 0.3)]
    frames = []
    for k in range(count):
        scene = sample_scene(env, TASKS[k % len(TASKS)], rng)
        names = dict(scene.objects)
        free = iter(spots[i] for i in rng.permutation(len(spots)))
        for name, obj in env.library.items():
            if len(names) + ("robot0" not in names) >= objects:
                break
            if name not in names and obj.category != "person":
                env.place_on_table(name, next(free), yaw=float(rng.uniform(-1, 1)))
                names[name] = obj.category
        names.setdefault("robot0", "robot")
        env.sim.forward()
        frames.append(frame_from_env(env, spec, names))
    env.close()
    return frames


def stages(model, frames, repeats: int) -> dict[str, dict[str, float]]:
    """Milliseconds of each stage on ``frames``: detection + features, heads, reasoner +
    explanations."""
    import torch

    from neupro_gym.reasoning import explain

    detections = model.detector.detect(frames)
    objects, keep = model.scenes(detections)
    batch = model.grounder.ground(objects)
    unary, pair = model.atom_features(frames, detections, keep, batch)
    crops = model.object_crops(frames, detections, keep) if model.rgb else None
    with torch.no_grad():
        values = model.logits(batch, unary, pair, crops).sigmoid()

        def features():
            d = model.detector.detect(frames)
            o, k = model.scenes(d)
            model.atom_features(frames, d, k, model.grounder.ground(o))
            if model.rgb:
                model.object_crops(frames, d, k)

        def reason():
            model.reasoner(batch, values)
            explain(batch, values, top_k=1)

        return {
            "detect + features": timed(features, repeats),
            "heads": timed(lambda: model.logits(batch, unary, pair, crops), repeats),
            "reasoner + explanations": timed(reason, repeats),
        }


def main() -> None:
    import torch

    from neupro_gym.logic import load_program
    from neupro_gym.perception.checkpoint import CheckpointError
    from neupro_gym.perception.model import NeuproModel
    from neupro_gym.rules import rule_path

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", default="default", help="model folder or 'default'")
    parser.add_argument("--data", type=Path, help="dataset for the training throughput")
    parser.add_argument("--objects", type=int, default=12)
    parser.add_argument("--repeats", type=int, default=50)
    parser.add_argument("--json", type=Path, help="write the figures here")
    args = parser.parse_args()
    load_before = os.getloadavg()  # other jobs on the machine, before this one adds to it
    torch.set_num_threads(1)
    try:
        model = NeuproModel.load(args.model)
    except CheckpointError:  # no shipped model yet: the same network, untrained, costs the same
        model = NeuproModel(load_program(rule_path("sim_reason.pl")))
    frames = render_frames(model, args.objects, 8, seed=1)
    sizes = [len(model.scenes(model.detector.detect([f]))[0][0]) for f in frames]
    with torch.no_grad():
        one = timed(lambda: model.predict(frames[:1]), args.repeats)
        eight = timed(lambda: model.predict(frames), args.repeats)
    results = {
        "objects_per_frame": sizes,
        "atoms_per_frame": model.perceive(frames).batch.num_atoms / len(frames),
        "ms_per_frame_batch_1": one,
        "ms_per_frame_batch_8": {k: v / 8 for k, v in eight.items()},
        "stages_batch_1": stages(model, frames[:1], args.repeats),
        "stages_batch_8_per_frame": {
            k: {t: v / 8 for t, v in d.items()}
            for k, d in stages(model, frames, args.repeats).items()
        },
        "load_average": {"before": load_before, "after": os.getloadavg()},
        "view_spec": {
            "cameras": list(model.view_spec.cameras),
            "size": model.view_spec.size,
            "rgb": model.view_spec.rgb,
        },
    }
    if args.data is not None:
        from neupro_gym.training import TrainConfig, train_model

        trained = train_model(args.data, TrainConfig(epochs=3, val_group=None), progress=False)
        results["training_frames_per_second"] = trained.history.frames_per_second

    one, eight = results["ms_per_frame_batch_1"], results["ms_per_frame_batch_8"]
    print(
        f"NEUPRO perception, views -> rule values + explanations ({max(sizes)} objects, "
        f"cameras {', '.join(model.view_spec.cameras)} at {model.view_spec.size} px, "
        f"rendering excluded; median of {args.repeats}; load average "
        f"{results['load_average']['before'][0]:.2f} before, "
        f"{results['load_average']['after'][0]:.2f} after)"
    )
    print("| measure | CPU ms | wall ms | target |")
    print("|---|---|---|---|")
    print(f"| 1 frame, per frame | {one['cpu']:.2f} | {one['wall']:.2f} | 3 |")
    print(f"| batch of 8, per frame | {eight['cpu']:.2f} | {eight['wall']:.2f} | 1 |")
    for label, key in (("1 frame", "stages_batch_1"), ("batch 8", "stages_batch_8_per_frame")):
        for stage, t in results[key].items():
            print(f"| {label}: {stage} | {t['cpu']:.2f} | {t['wall']:.2f} | |")
    if "training_frames_per_second" in results:
        print(f"training throughput: {results['training_frames_per_second']:.0f} frames/s")
    if args.json:
        args.json.write_text(json.dumps(results, indent=2) + "\n")


if __name__ == "__main__":
    main()
