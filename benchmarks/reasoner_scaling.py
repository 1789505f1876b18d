"""Scalability of the graph reasoner against two dense baselines.

Three reasoners evaluate the same generated programs on the same scenes from the same grounding,
and their outputs are checked to agree:

* ``graph``: :class:`~neupro_gym.reasoning.GraphReasoner` (index/scatter over literal edges, in
  log space, one autograd function forward and backward);
* ``strong dense``: :class:`~neupro_gym.reasoning.PaddedReasoner`, the dense baseline a reviewer
  would write: it indexes only head atoms, pads to the most groundings per head over the
  flattened batch, masks padded groundings instead of multiplying zeros into the product, and
  evaluates each stratum once;
* ``NSFR algorithm``: :class:`~neupro_gym.reasoning.TensorReasoner`, NSFR's dense algorithm as
  published (a ``(C, G, S, L)`` index over every clause, atom and substitution slot, chained to
  the fixpoint), the baseline of the paper's comparison.

For each workload and reasoner we measure

* training time per step: forward + backward of the BCE between the reasoner's outputs and
  random rule labels, through the reasoner into a learnable valuation (logits of every perceived
  ground atom, through a sigmoid), plus an Adam step;
* inference time: one forward pass under ``torch.no_grad()``;
* peak memory of a training step, and the memory of the reasoner's index structures.

Times are medians of at least ``--repeats`` calls after one warm-up call (more calls while the
time budget lasts), at one torch thread and at all threads (``os.cpu_count()``); every variant
gets the same treatment. On a machine whose cores are shared with other work, compare the
ratios of one run, not absolute times across runs.

Peak memory is the high-water mark of the bytes of tensor storage alive during one training
step (after a warm-up step), counted exactly: a ``TorchDispatchMode`` sees every operator of the
forward pass, the backward pass and the optimizer step and adds each output whose storage is new
(not an input's, so views and in-place updates add nothing); a ``weakref.finalize`` on the
storage subtracts it when it is freed. Buffers an operator allocates and frees inside itself are
not seen. Index structures are built once per batch and exist before the step, so they are
reported apart ("index").

Workloads: ``safety`` programs follow realistic safety rules (8 to 12 objects of 6 or more
classes, 2 to 4 body literals with negation, class constants, background knowledge and two
levels of derived predicates); the ``paper`` workload is shaped like the paper's comparison: few
clauses (one per rule, no derived predicates) over one shared atom set (4 objects). A sweep
varies the number of rules (10 to 10,000) and objects (4 to 50) at one thread. A dense baseline
is skipped where its predicted peak exceeds ``--dense-limit-gib``, and the table says so.

    .venv/bin/python benchmarks/reasoner_scaling.py --json results.json   # full run
    .venv/bin/python benchmarks/reasoner_scaling.py --quick               # smaller sweep
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import os
import platform
import random
import statistics
import sys
import time
import weakref
from dataclasses import asdict, dataclass, field

import torch
from torch.utils._python_dispatch import TorchDispatchMode
from torch.utils._pytree import tree_flatten

from neupro_gym.logic import parse_program
from neupro_gym.reasoning import GraphReasoner, Grounder, PaddedReasoner, TensorReasoner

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


PAPER_RELATIONS = ["holding", "close", "near", "above"]


def make_paper_program(num_rules: int, seed: int = 0) -> str:
    """``num_rules`` single-clause rules of two or three literals over one shared atom set (four
    classes, four binary and two unary perceived predicates), as in the paper's comparison."""
    rng = random.Random(seed)
    classes = ["gripper", "person", "knife", "cup"]
    perceived = [f"{r}/2" for r in PAPER_RELATIONS] + [f"{p}/1" for p in PROPERTIES]
    lines = [f":- classes([{', '.join(classes)}]).", f":- perceived([{', '.join(perceived)}])."]
    for i in range(num_rules):
        body = [f"{rng.choice(PAPER_RELATIONS)}(X, Y)", f"{rng.choice(classes)}(Y)"]
        if rng.random() < 0.5:
            body.append(f"{rng.choice(PROPERTIES)}(X)")
        lines.append(f"violation(r{i}) :- {rng.choice(classes)}(X), {', '.join(body)}.")
    return "\n".join(lines) + "\n"


def make_paper_scenes(count: int) -> list[dict[str, str]]:
    return [{"gripper0": "gripper", "person0": "person", "knife0": "knife", "cup0": "cup"}] * count


# measurements ----------------------------------------------------------------------------------

KINDS = {"graph": GraphReasoner, "strong dense": PaddedReasoner, "NSFR algorithm": TensorReasoner}


@dataclass
class Case:
    rules: int
    objects: tuple[int, int]
    scenes: int
    workload: str = "safety"
    seed: int = 0

    @property
    def label(self) -> str:
        lo, hi = self.objects
        objects = f"{lo}-{hi}" if lo != hi else str(lo)
        return f"{self.workload}, {self.rules} rules, {objects} objects"


@dataclass
class Run:
    """One reasoner on one workload; times per thread count (as a string key, for JSON)."""

    train_ms: dict[str, float] = field(default_factory=dict)
    infer_ms: dict[str, float] = field(default_factory=dict)
    repeats: dict[str, int] = field(default_factory=dict)
    peak_mib: float | None = None
    index_mib: float | None = None
    max_difference: float | None = None  # against the graph reasoner's outputs
    skipped: str | None = None


@dataclass
class Figures:
    case: dict
    conjunctions: int
    edges: int
    perceived_atoms: int
    nsfr_shape: list[int]
    runs: dict[str, Run]


def build(case: Case):
    if case.workload == "paper":
        program = parse_program(make_paper_program(case.rules, case.seed))
        scenes = make_paper_scenes(case.scenes)
    else:
        program = parse_program(make_program(case.rules, case.seed))
        scenes = make_scenes(case.scenes, case.objects, case.seed)
    return program, Grounder(program).ground(scenes)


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


def median_ms(fn, repeats: int, budget_s: float) -> tuple[float, int]:
    """``(median wall time in ms, calls timed)``: one warm-up call, then ``repeats`` calls, and
    more (up to 50) while ``budget_s`` lasts; after a warm-up over a second, exactly 3 calls."""
    t0 = time.perf_counter()
    fn()
    if time.perf_counter() - t0 > 1.0:
        repeats, budget_s = 3, 0.0
    times: list[float] = []
    start = time.perf_counter()
    while len(times) < repeats or (time.perf_counter() - start < budget_s and len(times) < 50):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1000 * statistics.median(times), len(times)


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


def index_bytes(name: str, reasoner, batch) -> int:
    """Bytes of the index structures a reasoner keeps for ``batch``."""
    if name == "graph":
        total = tensor_bytes(batch.atom_scene, batch.atom_pred, batch.atom_args)
        for layer in batch.layers:
            total += tensor_bytes(
                layer.src, layer.sign, layer.bias, layer.lit_conj, layer.conj_out, layer.read
            )
        return total
    if name == "strong dense":
        return sum(tensor_bytes(p.index, p.mask) for p in reasoner.plan(batch))
    return tensor_bytes(*(t for t in reasoner._plan(batch) if isinstance(t, torch.Tensor)))


def predicted_peak(name: str, reasoner, batch) -> int:
    """Bytes a dense training step is expected to hold at its peak: its largest gathered tensor
    (float32), times the layers it runs, times 6 (measured on the default case)."""
    if name == "strong dense":
        return 4 * 6 * sum(p.index.numel() for p in reasoner.plan(batch))
    return 4 * math.prod(reasoner.dense_shape(batch)) * len(batch.layers) * 6


def measure(case: Case, threads: list[int], args) -> Figures:
    program, batch = build(case)
    reasoners = {name: kind(program) for name, kind in KINDS.items()}
    edges = sum(int(layer.src.numel()) for layer in batch.layers)
    figures = Figures(
        case=asdict(case),
        conjunctions=sum(layer.num_conj for layer in batch.layers),
        edges=edges,
        perceived_atoms=batch.num_atoms,
        nsfr_shape=list(reasoners["NSFR algorithm"].dense_shape(batch)),
        runs={},
    )
    values = torch.rand(batch.num_atoms, generator=torch.Generator().manual_seed(1))
    with torch.no_grad():
        reference = reasoners["graph"](batch, values)
    for name, reasoner in reasoners.items():
        run = figures.runs[name] = Run()
        if name != "graph":
            guess = predicted_peak(name, reasoner, batch)  # NSFR's: without building its index
            if guess > args.dense_limit_gib * 2**30:
                run.skipped = f"predicted peak {guess / 2**30:.1f} GiB"
                continue
            with torch.no_grad():
                run.max_difference = float((reasoner(batch, values) - reference).abs().max())
        run.index_mib = index_bytes(name, reasoner, batch) / MIB
        for count in threads:
            torch.set_num_threads(count)
            for key, train in (("train_ms", True), ("infer_ms", False)):
                ms, calls = median_ms(_step_fn(reasoner, batch, train), args.repeats, args.budget)
                getattr(run, key)[str(count)] = ms
                run.repeats[f"{key[:-3]}@{count}"] = calls
        torch.set_num_threads(threads[0])
        step = _step_fn(reasoner, batch, True)
        step()
        run.peak_mib = peak_mib(step)
    return figures


# report -------------------------------------------------------------------------------------------


def _ms(value: float | None) -> str:
    return "-" if value is None else f"{value:.2f}" if value < 100 else f"{value:.0f}"


def _mib(value: float | None) -> str:
    if value is None:
        return "-"
    return f"{value:.3f}" if value < 1 else f"{value:.1f}" if value < 100 else f"{value:.0f}"


def _ratio(a: float | None, b: float | None) -> str:
    return f"{a / b:.1f}x" if a is not None and b else "-"


def table(rows: list[Figures], threads: list[int]) -> str:
    """One line per workload and reasoner; ratios are the baseline's over the graph's."""
    one, every = str(threads[0]), str(threads[-1])
    counts = " / ".join(dict.fromkeys([one, every]))
    header = (
        f"| workload | edges | reasoner | train ms ({counts} threads) | infer ms ({counts}) | "
        f"peak MiB | index MiB | train / infer / peak vs graph ({one} thread) |"
    )
    lines = [header, "|" + "---|" * 8]
    for r in rows:
        graph = r.runs["graph"]
        for name, run in r.runs.items():
            if run.skipped:
                lines.append(
                    f"| {Case(**r.case).label} | {r.edges} | {name} | skipped: {run.skipped} "
                    "| | | | |"
                )
                continue
            train = " / ".join(_ms(run.train_ms.get(t)) for t in dict.fromkeys([one, every]))
            infer = " / ".join(_ms(run.infer_ms.get(t)) for t in dict.fromkeys([one, every]))
            versus = (
                "-"
                if name == "graph"
                else " / ".join(
                    [
                        _ratio(run.train_ms.get(one), graph.train_ms.get(one)),
                        _ratio(run.infer_ms.get(one), graph.infer_ms.get(one)),
                        _ratio(run.peak_mib, graph.peak_mib),
                    ]
                )
            )
            lines.append(
                f"| {Case(**r.case).label} | {r.edges} | {name} | {train} | {infer} | "
                f"{_mib(run.peak_mib)} | {_mib(run.index_mib)} | {versus} |"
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


def targets(row: Figures, baseline: str, goals: dict[str, float], thread: str) -> dict:
    """``{"measured", "goal"}`` per ratio of ``baseline`` over the graph, at ``thread``."""
    graph, other = row.runs["graph"], row.runs[baseline]
    measured: dict[str, float | None] = dict.fromkeys(goals)
    if not other.skipped:
        measured = {
            "train_speedup": other.train_ms[thread] / graph.train_ms[thread],
            "memory_reduction": other.peak_mib / graph.peak_mib,
            "infer_speedup": other.infer_ms[thread] / graph.infer_ms[thread],
        }
    return {k: {"measured": measured[k], "goal": goals[k]} for k in goals}


def verdicts(title: str, found: dict) -> list[str]:
    lines = [title]
    for key, target in found.items():
        measured, goal = target["measured"], target["goal"]
        if measured is None:
            lines.append(f"- {key.replace('_', ' ')}: not measured")
        else:
            verdict = "met" if measured >= goal else "NOT met"
            lines.append(
                f"- {key.replace('_', ' ')}: {measured:.1f}x (target {goal:g}x): {verdict}"
            )
    return lines


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="a smaller sweep, fewer repeats")
    parser.add_argument("--json", metavar="PATH", help="write the figures as JSON")
    parser.add_argument("--scenes", type=int, default=4, help="scenes per batch (default: 4)")
    parser.add_argument("--repeats", type=int, default=5, help="timed calls at least (>= 3)")
    parser.add_argument("--budget", type=float, default=1.0, help="seconds per timing, at most")
    parser.add_argument(
        "--dense-limit-gib",
        type=float,
        default=6.0,
        help="skip a dense baseline above this predicted peak (default: 6)",
    )
    args = parser.parse_args(argv)
    if args.repeats < 3:
        parser.error("--repeats must be at least 3")
    if args.quick:
        args.budget = min(args.budget, 0.3)
    threads = sorted({1, os.cpu_count() or 1})

    main_case = Case(102, (8, 12), args.scenes)
    crowded = Case(102, (25, 25), args.scenes)
    paper = Case(102, (4, 4), args.scenes, workload="paper")
    if args.quick:
        rule_sweep, object_sweep = [10, 1000], [4, 50]
    else:
        rule_sweep = [10, 32, 316, 1000, 3162, 10000]
        object_sweep = [4, 8, 50]
    headline = [main_case, crowded, paper]
    sweep_cases = [Case(n, (10, 10), args.scenes) for n in rule_sweep]
    sweep_cases += [Case(102, (n, n), args.scenes) for n in object_sweep]

    def run_all(cases: list[Case], counts: list[int]) -> list[Figures]:
        rows = []
        for case in cases:
            started = time.perf_counter()
            rows.append(measure(case, counts, args))
            print(
                f"measured {case.label} in {time.perf_counter() - started:.1f} s",
                file=sys.stderr,
                flush=True,
            )
        return rows

    main_rows = run_all(headline, threads)
    sweep = run_all(sweep_cases, threads[:1])
    print(f"## Graph reasoner against two dense baselines, {args.scenes} scenes per batch\n")
    print(table(main_rows, threads))
    print("\n## Sweep (one thread)\n")
    print(table(sweep, threads[:1]))
    fit_rows = [main_rows[0], main_rows[1], *sweep]
    edges = [float(r.edges) for r in fit_rows]
    fit = {
        key: linear_fit(edges, [getattr(r.runs["graph"], key)["1"] for r in fit_rows])
        for key in ("train_ms", "infer_ms")
    }
    fit["peak_mib"] = linear_fit(edges, [r.runs["graph"].peak_mib for r in fit_rows])
    print("\nGraph reasoner against the number of literal edges (least squares, one thread):")
    for key, unit in [("train_ms", "ms"), ("infer_ms", "ms"), ("peak_mib", "MiB")]:
        f = fit[key]
        print(
            f"- {key.rsplit('_', 1)[0]}: {f['intercept']:.2f} {unit} + "
            f"{f['slope'] * 1e6:.1f} {unit} per million edges, R^2 = {f['r_squared']:.3f}"
        )
    differences = [
        run.max_difference
        for r in main_rows + sweep
        for run in r.runs.values()
        if run.max_difference is not None
    ]
    print(f"\nLargest output difference to the graph reasoner: {max(differences):.1e}")

    one = "1"
    faithful = targets(
        main_rows[0],
        "NSFR algorithm",
        {"train_speedup": 10.0, "memory_reduction": 15.0, "infer_speedup": 2.0},
        one,
    )
    strong = targets(
        main_rows[0],
        "strong dense",
        {"train_speedup": 2.0, "memory_reduction": 15.0, "infer_speedup": 2.0},
        one,
    )
    crowded_strong = targets(
        main_rows[1],
        "strong dense",
        {"train_speedup": 10.0, "memory_reduction": 15.0, "infer_speedup": 2.0},
        one,
    )
    strong["train_speedup_25_objects"] = crowded_strong["train_speedup"]
    paper_targets = targets(
        main_rows[2],
        "NSFR algorithm",
        {"train_speedup": 9.1, "memory_reduction": 14.3, "infer_speedup": 1.6},
        one,
    )
    print()
    print("\n".join(verdicts("Targets against the NSFR algorithm, 102 rules:", faithful)))
    print("\n".join(verdicts("Targets against the strong dense baseline, 102 rules:", strong)))
    print("\n".join(verdicts("The paper's ratios on the paper-shaped workload:", paper_targets)))
    if args.json:
        report = {
            "machine": {
                "python": platform.python_version(),
                "torch": torch.__version__,
                "threads": threads,
                "cpus": os.cpu_count(),
                "processor": platform.processor() or platform.machine(),
                "load_average": os.getloadavg(),
            },
            "main": [asdict(r) for r in main_rows],
            "sweep": [asdict(r) for r in sweep],
            "graph_linearity": fit,
            "targets": faithful,
            "targets_strong": strong,
            "paper_workload": paper_targets,
        }
        with open(args.json, "w") as out:
            json.dump(report, out, indent=2)
        print(f"\nwrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
