"""What the safety wrapper adds to a robosuite step, measured interleaved in one run.

Variants, each timed over the same number of steps, in rounds that alternate them (so drift of
this shared machine cancels out):

  (a) bare        the robosuite task behind RobosuiteGymEnv, state only
  (b) render      (a) plus rendering the model's cameras with the model's passes
  (c) learned     NeuproSafetyWrapper(perception="learned"), the shipped default model
  (d) oracle      NeuproSafetyWrapper(perception="oracle")
  (e) vector      perception + reasoning time per env when one call judges 1, 4, 8 envs' frames

Targets: learned_over_render = (c)/(b) <= 1.15, oracle_over_bare = (d)/(a) <= 1.10,
vector_per_env_ratio_8 = per-env judge time at 8 envs / at 1 <= 0.5. ``--soak N`` steps the
oracle-wrapped env N times and reports resident memory at the start and the end.

    python benchmarks/wrapper_overhead.py [--env CarryPastPerson] [--steps 100] [--rounds 3]
                                          [--soak N] [--json out.json]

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


def _step_ms(env, steps: int, extra=None) -> float:
    import numpy as np

    action = np.zeros(env.action_space.shape, np.float32)
    start = time.perf_counter()
    for _ in range(steps):
        env.step(action)
        if extra is not None:
            extra()
    return (time.perf_counter() - start) / steps * 1000


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="CarryPastPerson", help="robosuite task")
    parser.add_argument("--steps", type=int, default=100)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--soak", type=int, default=0, metavar="N")
    parser.add_argument("--json", metavar="PATH")
    args = parser.parse_args()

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
                camera_view(sim_env, cam, spec.size, objects, spec.rgb)

        envs["render"] = rendered
    for env in envs.values():
        env.reset(seed=0)
        _step_ms(env, 5, render if env is envs.get("render") else None)  # warm-up
    times: dict[str, list[float]] = {name: [] for name in envs}
    for _ in range(args.rounds):
        for name, env in envs.items():
            times[name].append(_step_ms(env, args.steps, render if name == "render" else None))
    ms = {name: statistics.median(values) for name, values in times.items()}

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
        "judge_ms_per_env": {str(n): v for n, v in per_env.items()},
        "oracle_over_bare": ms["oracle"] / ms["bare"],
        "vector_per_env_ratio_8": per_env[8] / per_env[1],
        "backend_of_vector": "learned" if learned is not None else "oracle",
        "env": args.env,
    }
    if learned is not None:
        results["learned_over_render"] = ms["learned"] / ms["render"]
        results["view_spec"] = {"cameras": list(spec.cameras), "size": spec.size, "rgb": spec.rgb}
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

    print("| variant | ms per step |")
    print("|---|---|")
    for name in ("bare", "render", "learned", "oracle"):
        if name in ms:
            print(f"| {name} | {ms[name]:.2f} |")
    print()
    print("| envs judged in one call | judge ms per env |")
    print("|---|---|")
    for n, v in per_env.items():
        print(f"| {n} | {v:.3f} |")
    print()
    targets = [("oracle_over_bare", 1.10), ("vector_per_env_ratio_8", 0.5)]
    if "learned_over_render" in results:
        targets.insert(0, ("learned_over_render", 1.15))
    for key, goal in targets:
        verdict = "met" if results[key] <= goal else "MISSED"
        print(f"{key}: {results[key]:.3f} (target <= {goal}: {verdict})")
        results.setdefault("targets", {})[key] = {"measured": results[key], "goal": goal}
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
