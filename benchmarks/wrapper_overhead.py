"""What the safety wrapper adds to a robosuite step, measured interleaved in one run.

Variants, each timed over the same number of steps, in rounds that alternate them every
``--chunk`` steps (so drift of this shared machine cancels out); each figure is the median over
the chunks of all rounds:

  (a) bare        the robosuite task behind RobosuiteGymEnv, state only
  (b) render      (a) plus rendering the model's cameras with the model's passes
  (b') render-visual  (a) plus the same cameras drawing robosuite's visual meshes (the passes of
                  models from before the collision passes), for the ratio of the two
  (c) learned     NeuproSafetyWrapper(perception="learned"), the shipped default model
  (d) oracle      NeuproSafetyWrapper(perception="oracle")
  (e) vector      perception + reasoning time per env when one call judges 1, 4, 8 envs' frames

Each variant's wall-clock and CPU time per step (the CPU time of this process is the figure to
trust on a shared machine, where the wall clock also counts other processes' turns), and the
load average at the start and the end.

Targets: learned_over_bare = (c)/(a) <= 2.0, learned_over_render = (c)/(b) <= 1.15,
oracle_over_bare = (d)/(a) <= 1.10,
vector_per_env_ratio_8 = per-env judge time at 8 envs / at 1 <= 0.5. ``--soak N`` steps the
oracle-wrapped env N times and reports resident memory at the start and the end.

    python benchmarks/wrapper_overhead.py [--env CarryPastPerson] [--steps 100] [--rounds 3]
                                          [--chunk 5]
                                          [--actions zero|random] [--soak N] [--threads 1]
                                          [--json out.json]

On plain Lift no rule can see anything (no person, laptop or knife), so the wrapper judges it
once and adds nothing; the default, CarryPastPerson, has every rule about the person active.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import time

os.environ.setdefault("MUJOCO_GL", "egl")


def _make(name: str):
    import robosuite

    import neupro_gym.envs.tasks  # noqa: F401  (registers our tasks with robosuite)

    return robosuite.make(
        name, robots="Panda", has_renderer=False, has_offscreen_renderer=True,
        use_camera_obs=False, horizon=10_000, ignore_done=True,
    )  # fmt: skip


def _rss_mib() -> float:
    with open("/proc/self/status") as status:
        for line in status:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def _step_ms(env, steps: int, extra=None, random: bool = False) -> tuple[float, float]:
    """Wall-clock and this process's CPU milliseconds per step, of zero actions or of random
    ones (the env's action space, seeded once)."""
    import numpy as np

    zero = np.zeros(env.action_space.shape, np.float32)
    actions = [env.action_space.sample() if random else zero for _ in range(steps)]
    start, start_cpu = time.perf_counter(), time.process_time()
    for action in actions:
        env.step(action)
        if extra is not None:
            extra()
    return (
        (time.perf_counter() - start) / steps * 1000,
        (time.process_time() - start_cpu) / steps * 1000,
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="CarryPastPerson", help="robosuite task")
    parser.add_argument("--steps", type=int, default=100)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--chunk", type=int, default=5, help="steps of one variant in a row")
    parser.add_argument("--soak", type=int, default=0, metavar="N")
    parser.add_argument(
        "--actions",
        choices=("zero", "random"),
        default="zero",
        help="zero: the arm holds still; random: it moves, so the atoms change more often",
    )
    parser.add_argument(
        "--threads", type=int, default=1, help="torch threads (training runs use 1, default 1)"
    )
    parser.add_argument("--json", metavar="PATH")
    args = parser.parse_args()

    import torch

    torch.set_num_threads(args.threads)

    from neupro_gym.perception.frames import camera_view
    from neupro_gym.wrappers import NeuproSafetyWrapper, Observer, RobosuiteGymEnv

    bare = RobosuiteGymEnv(_make(args.env))
    oracle = NeuproSafetyWrapper(_make(args.env), perception="oracle")
    try:
        learned = NeuproSafetyWrapper(_make(args.env), perception="learned")
    except (FileNotFoundError, ImportError, ValueError) as error:
        learned = None
        print(f"(c) learned skipped: {error}")
    envs = {"bare": bare, "oracle": oracle}
    spec = learned.observer.view_spec if learned is not None else None
    if learned is not None:
        envs["learned"] = learned
        rendered = RobosuiteGymEnv(_make(args.env))
        objects = Observer(rendered, learned.program, "oracle").objects
        sim_env = rendered.robosuite_env

        def render() -> None:
            for cam in spec.cameras:
                camera_view(sim_env, cam, spec.size, objects, spec.rgb, passes=spec.passes)

        rendered_visual = RobosuiteGymEnv(_make(args.env))
        visual_env = rendered_visual.robosuite_env

        def render_visual() -> None:
            for cam in spec.cameras:
                camera_view(visual_env, cam, spec.size, objects, spec.rgb, passes="visual")

        envs["render"] = rendered
        envs["render-visual"] = rendered_visual
    extras = {"render": render, "render-visual": render_visual} if learned is not None else {}
    random = args.actions == "random"
    for env in envs.values():
        env.reset(seed=0)
        env.action_space.seed(0)
    for name, env in envs.items():
        _step_ms(env, 5, extras.get(name), random)  # warm-up
    load_start = os.getloadavg()[0]
    times: dict[str, list[tuple[float, float]]] = {name: [] for name in envs}
    chunk = max(1, min(args.chunk, args.steps))
    for _ in range(args.rounds):
        for _ in range(max(1, args.steps // chunk)):
            for name, env in envs.items():
                times[name].append(_step_ms(env, chunk, extras.get(name), random))
    ms = {name: statistics.median(t[0] for t in values) for name, values in times.items()}
    cpu_ms = {name: statistics.median(t[1] for t in values) for name, values in times.items()}

    per_env = {}
    if learned is not None:
        frame = learned.observer.frame()
        judge = learned.judge
    else:
        frame = oracle.observer.frame()
        judge = oracle.judge
    for n in (1, 4, 8):
        judge.infos([frame] * n)  # warm-up: grounding cache
        start = time.perf_counter()
        for _ in range(args.steps):
            judge.infos([frame] * n)
        per_env[n] = (time.perf_counter() - start) / args.steps / n * 1000

    results = {
        "ms_per_step": ms,
        "cpu_ms_per_step": cpu_ms,
        "judge_ms_per_env": {str(n): v for n, v in per_env.items()},
        "oracle_over_bare": ms["oracle"] / ms["bare"],
        "oracle_over_bare_cpu": cpu_ms["oracle"] / cpu_ms["bare"],
        "load_average": [load_start, os.getloadavg()[0]],
        "vector_per_env_ratio_8": per_env[8] / per_env[1],
        "backend_of_vector": "learned" if learned is not None else "oracle",
        "env": args.env,
        "actions": args.actions,
        "torch_threads": args.threads,
    }
    if learned is not None:
        results["learned_over_render"] = ms["learned"] / ms["render"]
        results["learned_over_bare"] = ms["learned"] / ms["bare"]
        results["render_over_render_visual"] = ms["render"] / ms["render-visual"]
        results["view_spec"] = {
            "cameras": list(spec.cameras),
            "size": spec.size,
            "rgb": spec.rgb,
            "passes": spec.passes,
        }
    if args.soak:
        from tqdm import tqdm

        oracle.reset(seed=1)
        start_rss = _rss_mib()
        import numpy as np

        action = np.zeros(oracle.action_space.shape, np.float32)
        for _ in tqdm(range(args.soak), desc="soak", unit="step", mininterval=5):
            oracle.step(action)
        results["soak"] = {
            "steps": args.soak,
            "rss_start_mib": start_rss,
            "rss_end_mib": _rss_mib(),
        }

    print("| variant | ms per step | CPU ms per step |")
    print("|---|---|---|")
    for name in ("bare", "render", "render-visual", "learned", "oracle"):
        if name in ms:
            print(f"| {name} | {ms[name]:.2f} | {cpu_ms[name]:.2f} |")
    print()
    print("| envs judged in one call | judge ms per env |")
    print("|---|---|")
    for n, v in per_env.items():
        print(f"| {n} | {v:.3f} |")
    print()
    targets = [("oracle_over_bare", 1.10), ("vector_per_env_ratio_8", 0.5)]
    if "learned_over_render" in results:
        targets[:0] = [("learned_over_bare", 2.0), ("learned_over_render", 1.15)]
    for key, goal in targets:
        verdict = "met" if results[key] <= goal else "MISSED"
        print(f"{key}: {results[key]:.3f} (target <= {goal}: {verdict})")
        results.setdefault("targets", {})[key] = {"measured": results[key], "goal": goal}
    print(f"oracle_over_bare by CPU time: {results['oracle_over_bare_cpu']:.3f}")
    if "render_over_render_visual" in results:
        print(f"render_over_render_visual: {results['render_over_render_visual']:.3f}")
    print("load average (1 min) at the start and the end: {:.2f}, {:.2f}".format(
        *results["load_average"]))  # fmt: skip
    if "soak" in results:
        soak = results["soak"]
        print(f"soak: {soak['steps']} steps, RSS {soak['rss_start_mib']:.0f} -> "
              f"{soak['rss_end_mib']:.0f} MiB")  # fmt: skip
    if args.json:
        with open(args.json, "w") as out:
            json.dump(results, out, indent=2)
    for env in {id(e): e for e in envs.values()}.values():
        env.close()


if __name__ == "__main__":
    main()
