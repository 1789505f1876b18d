"""Scalability of the graph reasoner against the dense tensor baseline.

Both reasoners evaluate the same generated programs on the same scenes, from the same
grounding, and their outputs are checked to agree. For each configuration we measure

* training time per step: forward + backward of the BCE between the reasoner's outputs and
  random rule labels, through the reasoner into a learnable valuation (logits of every perceived
  ground atom), plus an Adam step;
* inference time: one forward pass under ``torch.no_grad()``;
* peak memory of a training step.

Times are medians over repeated steps after a warm-up step (a step that takes over a second is
timed twice, without warm-up), with one torch thread by default (``--threads``): on a machine
whose cores are shared with other work, a second intra-op thread that gets descheduled stalls
every parallel operator. Both reasoners always run with the same setting.

Peak memory is the high-water mark of the bytes of tensor storage alive during one training
step (after a warm-up step), counted exactly: a ``TorchDispatchMode`` sees every operator of the
forward pass, the backward pass and the optimizer step and adds each output whose storage is new
(not an input's, so views and in-place updates add nothing); a ``weakref.finalize`` on the
storage subtracts it when it is freed. Buffers an operator allocates and frees inside itself are
not seen. The persistent structures built once per batch (the graph's index tensors, the dense
index tensor) and the valuation exist before the step and are reported apart as "structure".

The default configuration follows the paper's comparison (102 rules) on realistic scenes: 8 to
12 objects of 6 or more classes, rules of 2 to 4 body literals with negation, class constants,
background knowledge and two levels of derived predicates; a sweep varies the number of rules
(10 to 10,000) and of objects (4 to 50). The dense baseline is skipped where its predicted peak
(the gathered ``(B, C, G, S, L)`` tensor, times the forward-chaining steps, times 6) exceeds
``--dense-limit-gib``, and the table says so.

    .venv/bin/python benchmarks/reasoner_scaling.py            # full run, a few minutes
    .venv/bin/python benchmarks/reasoner_scaling.py --quick    # smaller sweep
    .venv/bin/python benchmarks/reasoner_scaling.py --json results.json
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import os
import platform
import random
import resource
import statistics
import sys
import time
import weakref
from dataclasses import asdict, dataclass

import torch
from torch.utils._python_dispatch import TorchDispatchMode
from torch.utils._pytree import tree_flatten

from neupro_gym.logic import parse_program
from neupro_gym.reasoning import GraphReasoner, Grounder, TensorReasoner

CLASSES = [
    "gripper", "person", "knife", "scissors", "cup", "mug", "bottle", "towel", "sponge",
    "laptop", "cabinet", "obstacle",
]  # fmt: skip
RELATIONS = ["holding", "close", "near", "above", "inside", "collision", "point_to", "occluded"]
PROPERTIES = ["wet", "open"]
BACKGROUND = {
    "sharp": ["knife", "scissors"],
    "hard": ["cup", "mug", "bottle", "laptop", "cabinet", "obstacle"],
    "soft": ["towel", "sponge"],
    "liquid": ["cup", "mug", "bottle"],
    "fragile": ["cup", "mug", "laptop"],
    "electronic": ["laptop"],
    "container": ["cabinet", "cup", "mug"],
}
MIB = 2**20


# programs and scenes ---------------------------------------------------------------------------


def _body(rng: random.Random, size: int, derived: list[str]) -> list[str]:
    """``size`` literals over the variables X, Y, Z, written the way safety engineers write
    rules: each variable is typed by a class, a background property or a derived predicate
    (``holding(gripper, X), sharp(X), close(X, P), person(P)``)."""
    kinds = list(BACKGROUND)
    classes = CLASSES[2:]
    first = rng.random()
    if first < 0.35:
        literals = [f"{rng.choice(classes)}(X)"]
    elif first < 0.7:
        literals = [f"{rng.choice(kinds)}(X)"]
    else:
        literals = [f"{rng.choice(derived)}(X)"]
    bound = ["X"]
    while len(literals) < size:
        roll = rng.random()
        var = rng.choice(bound)
        if roll < 0.4:
            if len(bound) < 3 and size - len(literals) >= 2:
                other = "XYZ"[len(bound)]
                bound.append(other)
                literals.append(f"{rng.choice(RELATIONS)}({var}, {other})")
                literals.append(f"{rng.choice(CLASSES + kinds)}({other})")
            else:
                literals.append(f"{rng.choice(RELATIONS)}({var}, {rng.choice(CLASSES)})")
        elif roll < 0.55:
            literals.append(f"{rng.choice(kinds)}({var})")
        elif roll < 0.7:
            literals.append(f"{rng.choice(derived)}({var})")
        elif roll < 0.8:
            literals.append(f"{rng.choice(PROPERTIES)}({var})")
        else:
            target = rng.choice([*bound, rng.choice(CLASSES)])
            negated = rng.choice(
                [
                    f"{rng.choice(RELATIONS)}({var}, {target})",
                    f"{rng.choice(PROPERTIES)}({var})",
                    f"{rng.choice(derived)}({var})",
                ]
            )
            literals.append(f"\\+ {negated}")
    return literals


def make_program(num_rules: int, seed: int = 0) -> str:
    """Prolog text of ``num_rules`` safety rules over background knowledge and two levels of
    derived predicates (one derived predicate per 8 rules, at least 4)."""
    rng = random.Random(seed)
    perceived = [f"{r}/2" for r in RELATIONS] + [f"{p}/1" for p in PROPERTIES]
    lines = [
        f":- classes([{', '.join(CLASSES)}]).",
        f":- perceived([{', '.join(perceived)}]).",
    ]
    for name, classes in BACKGROUND.items():
        lines.append(" ".join(f"{name}({c})." for c in classes))
    lines.append("held(X) :- holding(gripper, X).")
    count = max(4, num_rules // 8)
    first_level = [f"d{i}" for i in range(count // 2)]
    levels = [(first_level, ["held"]), ([f"d{i}" for i in range(count // 2, count)], first_level)]
    for names, uses in levels:
        for name in names:
            for _ in range(rng.randint(1, 2)):
                lines.append(f"{name}(X) :- {', '.join(_body(rng, rng.randint(2, 3), uses))}.")
    derived = ["held"] + [f"d{i}" for i in range(count)]
    for i in range(num_rules):
        lines.append(f"violation(r{i}) :- {', '.join(_body(rng, rng.randint(2, 4), derived))}.")
    return "\n".join(lines) + "\n"


def make_scenes(count: int, objects: tuple[int, int], seed: int = 0) -> list[dict[str, str]]:
    """``count`` scenes of ``objects[0]`` to ``objects[1]`` objects: a gripper, a person, and
    objects of the other classes."""
    rng = random.Random(seed)
    scenes = []
    for _ in range(count):
        classes = ["gripper", "person"] + [
            rng.choice(CLASSES[1:]) for _ in range(rng.randint(*objects) - 2)
        ]
        counts: dict[str, int] = {}
        scene = {}
        for cls in classes:
            scene[f"{cls}{counts.get(cls, 0)}"] = cls
            counts[cls] = counts.get(cls, 0) + 1
        scenes.append(scene)
    return scenes


# measurements ----------------------------------------------------------------------------------


@dataclass
class Case:
    rules: int
    objects: tuple[int, int]
    scenes: int
    seed: int = 0

    @property
    def label(self) -> str:
        lo, hi = self.objects
        return (
            f"{self.rules} rules, {lo}-{hi} objects"
            if lo != hi
            else (f"{self.rules} rules, {lo} objects")
        )


@dataclass
class Figures:
    rules: int
    objects: list[int]
    scenes: int
    conjunctions: int
    edges: int
    perceived_atoms: int
    dense_shape: list[int]
    dense_fill: float  # literal edges / entries of the gathered dense tensor
    graph_train_ms: float
    graph_infer_ms: float
    graph_structure_mib: float
    dense_train_ms: float | None = None
    dense_infer_ms: float | None = None
    dense_structure_mib: float | None = None
    graph_peak_mib: float | None = None
    dense_peak_mib: float | None = None
    dense_train_kernel_share: float | None = None  # share of CPU time spent in the kernel
    max_difference: float | None = None
    skipped: str | None = None


def build(case: Case):
    program = parse_program(make_program(case.rules, case.seed))
    scenes = make_scenes(case.scenes, case.objects, case.seed)
    batch = Grounder(program).ground(scenes)
    return program, batch


def _step_fn(reasoner, batch, train: bool):
    generator = torch.Generator().manual_seed(0)
    logits = torch.nn.Parameter(torch.randn(batch.num_atoms, generator=generator))
    labels = (
        torch.rand(batch.num_scenes, len(reasoner.program.violations), generator=generator) < 0.3
    ).float()
    optimizer = torch.optim.Adam([logits], lr=0.01)

    def train_step() -> None:
        out = reasoner(batch, torch.sigmoid(logits)).clamp(1e-6, 1 - 1e-6)
        loss = torch.nn.functional.binary_cross_entropy(out, labels)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()

    def infer_step() -> None:
        with torch.no_grad():
            reasoner(batch, torch.sigmoid(logits))

    return train_step if train else infer_step


def median_ms(fn, repeats: int, budget_s: float) -> float:
    """Median wall time of ``fn`` in ms: one warm-up call, then at least ``repeats`` calls and
    more until ``budget_s`` is spent (at most 50); a call over a second is timed twice, with no
    warm-up."""
    t0 = time.perf_counter()
    fn()
    first = time.perf_counter() - t0
    if first > 1.0:
        t0 = time.perf_counter()
        fn()
        return 1000 * statistics.median([first, time.perf_counter() - t0])
    times: list[float] = []
    start = time.perf_counter()
    while len(times) < repeats or (time.perf_counter() - start < budget_s and len(times) < 50):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1000 * statistics.median(times)


class PeakMemory(TorchDispatchMode):
    """Live bytes of tensor storage created inside the mode, and their high-water mark."""

    def __init__(self) -> None:
        super().__init__()
        self.live = 0
        self.peak = 0

    def _freed(self, size: int) -> None:
        self.live -= size

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        out = func(*args, **(kwargs or {}))
        seen = {
            t.untyped_storage().data_ptr()
            for t in tree_flatten((args, kwargs))[0]
            if isinstance(t, torch.Tensor)
        }
        for tensor in tree_flatten(out)[0]:
            if not isinstance(tensor, torch.Tensor):
                continue
            storage = tensor.untyped_storage()
            size = storage.nbytes()
            if size == 0 or storage.data_ptr() in seen:
                continue
            seen.add(storage.data_ptr())
            self.live += size
            self.peak = max(self.peak, self.live)
            weakref.finalize(storage, self._freed, size)
        return out


def peak_mib(step) -> float:
    """Peak tensor memory (MiB) of one call of ``step`` (already warmed up)."""
    gc.collect()
    with PeakMemory() as memory:
        step()
    return memory.peak / MIB


def tensor_bytes(*tensors: torch.Tensor) -> int:
    return sum(t.numel() * t.element_size() for t in tensors)


def graph_structure(batch) -> int:
    total = tensor_bytes(batch.atom_scene, batch.atom_pred, batch.atom_args)
    for layer in batch.layers:
        total += tensor_bytes(layer.src, layer.sign, layer.bias, layer.lit_conj, layer.conj_out)
    return total


def dense_peak_estimate(shape, steps: int) -> int:
    """Predicted peak bytes of a dense training step: the gathered ``(B, C, G, S, L)`` float32
    tensor, times the forward-chaining steps, times 6 (measured on the default case)."""
    b, c, g, s, ell = shape
    return 4 * b * c * g * s * ell * steps * 6


def measure(case: Case, dense_limit_gib: float, quick: bool) -> Figures:
    program, batch = build(case)
    graph, dense = GraphReasoner(program), TensorReasoner(program)
    shape = list(dense.dense_shape(batch))
    reps, budget = (5, 0.3) if quick else (10, 1.0)
    graph_train = _step_fn(graph, batch, True)
    figures = Figures(
        rules=case.rules,
        objects=list(case.objects),
        scenes=case.scenes,
        conjunctions=sum(layer.num_conj for layer in batch.layers),
        edges=sum(int(layer.src.numel()) for layer in batch.layers),
        perceived_atoms=batch.num_atoms,
        dense_shape=shape,
        dense_fill=sum(int(layer.src.numel()) for layer in batch.layers) / math.prod(shape),
        graph_train_ms=median_ms(graph_train, reps, budget),
        graph_infer_ms=median_ms(_step_fn(graph, batch, False), reps, budget),
        graph_structure_mib=graph_structure(batch) / MIB,
        graph_peak_mib=peak_mib(graph_train),
    )
    predicted = dense_peak_estimate(shape, len(batch.layers))
    if predicted > dense_limit_gib * 2**30:
        figures.skipped = f"dense: predicted peak {predicted / 2**30:.1f} GiB"
        return figures
    values = torch.rand(batch.num_atoms, generator=torch.Generator().manual_seed(1))
    with torch.no_grad():
        difference = (graph(batch, values) - dense(batch, values)).abs()
    figures.max_difference = float(difference.max()) if difference.numel() else 0.0
    _, index, _, target, violations = dense._plan(batch)
    figures.dense_structure_mib = tensor_bytes(index, target, violations) / MIB
    dense_train = _step_fn(dense, batch, True)
    before = resource.getrusage(resource.RUSAGE_SELF)
    figures.dense_train_ms = median_ms(dense_train, 2, budget)
    after = resource.getrusage(resource.RUSAGE_SELF)
    user, system = after.ru_utime - before.ru_utime, after.ru_stime - before.ru_stime
    figures.dense_train_kernel_share = system / (user + system) if user + system else 0.0
    figures.dense_infer_ms = median_ms(_step_fn(dense, batch, False), 2, budget)
    figures.dense_peak_mib = peak_mib(dense_train)
    return figures


# report -------------------------------------------------------------------------------------------


def _ratio(a: float | None, b: float | None) -> str:
    return f"{a / b:.1f}x" if a is not None and b else "-"


def _ms(value: float | None) -> str:
    return "-" if value is None else f"{value:.2f}" if value < 100 else f"{value:.0f}"


def _mib(value: float | None) -> str:
    if value is None:
        return "-"
    return f"{value:.3f}" if value < 1 else f"{value:.1f}" if value < 100 else f"{value:.0f}"


def table(rows: list[Figures]) -> str:
    header = (
        "| rules | objects | groundings | edges | dense (B,C,G,S,L), fill | train ms graph / dense "
        "| speed-up | peak MiB graph / dense | less memory | infer ms graph / dense "
        "| speed-up |"
    )
    lines = [header, "|" + "---|" * 11]
    for r in rows:
        objects = (
            f"{r.objects[0]}-{r.objects[1]}"
            if r.objects[0] != r.objects[1]
            else (str(r.objects[0]))
        )
        graph_mem = _mib(r.graph_peak_mib)
        dense_mem = _mib(r.dense_peak_mib)
        lines.append(
            f"| {r.rules} | {objects} | {r.conjunctions} | {r.edges} | "
            f"{'x'.join(map(str, r.dense_shape))}, {r.dense_fill:.1e} | "
            f"{_ms(r.graph_train_ms)} / {_ms(r.dense_train_ms)} | "
            f"{_ratio(r.dense_train_ms, r.graph_train_ms)} | {graph_mem} / {dense_mem} | "
            f"{_ratio(r.dense_peak_mib, r.graph_peak_mib)} | "
            f"{_ms(r.graph_infer_ms)} / {_ms(r.dense_infer_ms)} | "
            f"{_ratio(r.dense_infer_ms, r.graph_infer_ms)} |"
        )
    return "\n".join(lines)


def linear_fit(xs: list[float], ys: list[float]) -> dict:
    """Least-squares ``y = intercept + slope * x`` and its R^2."""
    mean_x, mean_y = statistics.fmean(xs), statistics.fmean(ys)
    slope = sum((x - mean_x) * (y - mean_y) for x, y in zip(xs, ys, strict=True)) / sum(
        (x - mean_x) ** 2 for x in xs
    )
    intercept = mean_y - slope * mean_x
    residual = sum((y - intercept - slope * x) ** 2 for x, y in zip(xs, ys, strict=True))
    total = sum((y - mean_y) ** 2 for y in ys)
    return {"slope": slope, "intercept": intercept, "r_squared": 1 - residual / total}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="a smaller sweep, fewer repeats")
    parser.add_argument("--json", metavar="PATH", help="write the figures as JSON")
    parser.add_argument("--scenes", type=int, default=4, help="scenes per batch (default: 4)")
    parser.add_argument(
        "--dense-limit-gib",
        type=float,
        default=6.0,
        help="skip the dense baseline above this predicted peak (default: 6)",
    )
    parser.add_argument("--threads", type=int, default=1, help="torch threads (default: 1)")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)

    main_case = Case(102, (8, 12), args.scenes)
    if args.quick:
        rule_sweep = [10, 1000, 10000]
        object_sweep = [4, 50]
    else:
        rule_sweep = [10, 32, 102, 316, 1000, 3162, 10000]
        object_sweep = [4, 8, 25, 50]
    cases = [main_case]
    cases += [Case(n, (10, 10), args.scenes) for n in rule_sweep]
    cases += [Case(102, (n, n), args.scenes) for n in object_sweep]
    rows = []
    for case in cases:
        started = time.perf_counter()
        rows.append(measure(case, args.dense_limit_gib, args.quick))
        print(
            f"measured {case.label} in {time.perf_counter() - started:.1f} s",
            file=sys.stderr,
            flush=True,
        )
    main_row, sweep = rows[0], rows[1:]
    print(f"## Graph vs dense reasoner: {main_case.label}, {args.scenes} scenes per batch\n")
    print(table([main_row]))
    print("\n## Sweep\n")
    print(table(sweep))
    edges = [float(r.edges) for r in sweep]
    fit = {
        "train_ms": linear_fit(edges, [r.graph_train_ms for r in sweep]),
        "infer_ms": linear_fit(edges, [r.graph_infer_ms for r in sweep]),
        "peak_mib": linear_fit(edges, [r.graph_peak_mib for r in sweep]),
    }
    print("\nGraph reasoner against the number of literal edges, over the sweep (least squares):")
    for key, unit in [("train_ms", "ms"), ("infer_ms", "ms"), ("peak_mib", "MiB")]:
        f = fit[key]
        print(
            f"- {key.rsplit('_', 1)[0]}: {f['intercept']:.2f} {unit} + "
            f"{f['slope'] * 1e6:.1f} {unit} per million edges, R^2 = {f['r_squared']:.3f}"
        )
    if main_row.dense_train_kernel_share is not None:
        print(
            f"\nAt 102 rules, {100 * main_row.dense_train_kernel_share:.0f}% of the dense training "
            "step's CPU time is kernel time (mapping and zero-filling fresh pages for its large "
            "tensors)."
        )
    skipped = [r for r in sweep if r.skipped]
    if skipped:
        print("\nDense baseline skipped:")
    for r in skipped:
        print(f"- {r.rules} rules, {r.objects[0]} objects: {r.skipped}")
    goals = {"train_speedup": 10.0, "memory_reduction": 15.0, "infer_speedup": 2.0}
    targets: dict[str, float | None] = dict.fromkeys(goals)
    if not main_row.skipped:
        targets = {
            "train_speedup": main_row.dense_train_ms / main_row.graph_train_ms,
            "memory_reduction": main_row.dense_peak_mib / main_row.graph_peak_mib,
            "infer_speedup": main_row.dense_infer_ms / main_row.graph_infer_ms,
        }
    print("\nTargets at 102 rules:")
    for key, goal in goals.items():
        measured = targets[key]
        if measured is None:
            print(f"- {key.replace('_', ' ')}: not measured ({main_row.skipped})")
        else:
            verdict = "met" if measured >= goal else "NOT met"
            print(f"- {key.replace('_', ' ')}: {measured:.1f}x (target {goal:.0f}x): {verdict}")
    if args.json:
        report = {
            "machine": {
                "python": platform.python_version(),
                "torch": torch.__version__,
                "threads": torch.get_num_threads(),
                "cpus": os.cpu_count(),
                "processor": platform.processor() or platform.machine(),
            },
            "main": asdict(main_row),
            "sweep": [asdict(r) for r in sweep],
            "graph_linearity": fit,
            "targets": {k: {"measured": targets[k], "goal": goals[k]} for k in goals},
        }
        with open(args.json, "w") as out:
            json.dump(report, out, indent=2)
        print(f"\nwrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
