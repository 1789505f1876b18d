"""The reasoners against an independent, brute-force reading of the rule language.

Random programs (classes, perceived predicates, background facts, stacked derived predicates,
negation, class constants) are written as Prolog text, parsed, and evaluated by the reasoners;
the reference evaluators below enumerate every substitution over every object, with no
grounding, pruning or folding: a boolean one (Prolog's answer) and a soft one (product t-norm,
softor over all substitutions, in closed form).
"""

from __future__ import annotations

import decimal
import itertools
import random

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from neupro_gym.logic import parse_program
from neupro_gym.reasoning import GraphReasoner, Grounder, PaddedReasoner, TensorReasoner, evaluate

# ---------------------------------------------------------------------------------------------
# random programs: a spec the reference evaluators read, and its Prolog text


def _literal(rng, available, classes, variables, negated=False):
    """A literal over ``available`` predicates; arguments from ``variables`` or class names."""
    name, arity = rng.choice(available)
    args = []
    for _ in range(arity):
        if variables and rng.random() < 0.8:
            args.append(("var", rng.choice(variables)))
        else:
            args.append(("const", rng.choice(classes)))
    return (name, tuple(args), negated)


def random_spec(rng: random.Random) -> dict:
    classes = [f"c{i}" for i in range(rng.randint(2, 4))]
    perceived = {f"p{i}": rng.choice([0, 1, 1, 2, 2]) for i in range(rng.randint(1, 3))}
    facts = []  # (name, classes)
    background = {}
    for i in range(rng.randint(0, 2)):
        name, arity = f"b{i}", rng.randint(1, 2)
        background[name] = arity
        for _ in range(rng.randint(1, 3)):
            facts.append((name, tuple(rng.choice(classes) for _ in range(arity))))
    available = [(c, 1) for c in classes] + list(perceived.items()) + list(background.items())
    rules = []  # (head, head vars, body); head "violation:NAME" for safety rules
    derived = {}

    def clause(head, arity):
        variables = ["X", "Y", "Z"][: rng.randint(1, 3)]
        body = [_literal(rng, available, classes, variables) for _ in range(rng.randint(1, 3))]
        bound = sorted({a[1] for lit in body for a in lit[1] if a[0] == "var"})
        head_vars = [rng.choice(bound) if bound else "X" for _ in range(arity)]
        if head_vars and not bound:
            body.append((classes[0], (("var", "X"),), False))
            bound = ["X"]
        if rng.random() < 0.5:
            negated = _literal(rng, available, classes, bound, negated=True)
            body.insert(rng.randrange(len(body) + 1), negated)
        rules.append((head, tuple(head_vars), tuple(body)))

    for i in range(rng.randint(0, 3)):
        name, arity = f"d{i}", rng.randint(0, 2)
        for _ in range(rng.randint(1, 2)):
            clause(name, arity)
        derived[name] = arity
        available.append((name, arity))
    violations = [f"v{i}" for i in range(rng.randint(1, 3))]
    for name in violations:
        for _ in range(rng.randint(1, 2)):
            clause(f"violation:{name}", 0)
    return {
        "classes": classes,
        "perceived": perceived,
        "facts": facts,
        "rules": rules,
        "derived": derived,
        "violations": violations,
    }


def spec_text(spec: dict) -> str:
    def atom(name, args):
        return f"{name}({', '.join(args)})" if args else name

    lines = [
        f":- classes([{', '.join(spec['classes'])}]).",
        f":- perceived([{', '.join(f'{p}/{k}' for p, k in spec['perceived'].items())}]).",
    ]
    lines += [f"{atom(name, classes)}." for name, classes in spec["facts"]]
    for head, head_vars, body in spec["rules"]:
        goals = []
        for name, args, negated in body:
            text = atom(name, [value for _, value in args])
            goals.append(f"\\+ {text}" if negated else text)
        head_text = (
            f"violation({head.split(':')[1]})"
            if head.startswith("violation:")
            else atom(head, head_vars)
        )
        lines.append(f"{head_text} :- {', '.join(goals)}.")
    return "\n".join(lines) + "\n"


def random_scene(rng: random.Random, classes: list[str], most: int = 5) -> dict[str, str]:
    scene = {}
    for k in range(rng.randint(0, most)):
        scene[f"o{k}"] = rng.choice(classes)
    return scene


def all_atoms(spec: dict, scene: dict[str, str]) -> list[str]:
    names = list(scene)
    atoms = []
    for pred, arity in spec["perceived"].items():
        for args in itertools.product(names, repeat=arity):
            atoms.append(f"{pred}({','.join(args)})" if args else pred)
    return atoms


# ---------------------------------------------------------------------------------------------
# reference evaluators: every substitution of every variable, over every object


def _substitutions(spec, body, head_vars, scene):
    """Yield ``(head tuple, [(pred, args, negated)...])``; a class constant is a fresh variable
    plus a positive class literal."""
    names = list(scene)
    variables = sorted(
        {a[1] for _, args, _ in body for a in args if a[0] == "var"} | set(head_vars)
    )
    constants = [a[1] for _, args, _ in body for a in args if a[0] == "const"]
    for values in itertools.product(names, repeat=len(variables) + len(constants)):
        env = dict(zip(variables, values, strict=False))
        fresh = iter(values[len(variables) :])
        literals = []
        for name, args, negated in body:
            ground = []
            for kind, value in args:
                if kind == "var":
                    ground.append(env[value])
                else:
                    obj = next(fresh)
                    literals.append((value, (obj,), False))
                    ground.append(obj)
            literals.append((name, tuple(ground), negated))
        yield tuple(env[v] for v in head_vars), literals


def _closed_softor(xs, gamma):
    """``1 - (1 + sum((1 - x)^(-1/gamma) - 1))^(-gamma)``, in 60-digit decimals (no overflow)."""
    if any(x >= 1.0 for x in xs):
        return 1.0
    with decimal.localcontext() as context:
        context.prec = 60
        g = decimal.Decimal(gamma)
        total = sum((1 - decimal.Decimal(x)) ** (-1 / g) - 1 for x in xs)
        return float(1 - (1 + total) ** -g)


def reference(spec, scene, atoms, gamma=None):
    """``(prolog, soft)``: each violation's truth by brute-force Prolog and its soft value."""
    gamma_value = 0.1 if gamma is None else gamma
    truth: dict[tuple, bool] = {}
    soft: dict[tuple, float] = {}
    for name, classes in spec["facts"]:
        for objects in itertools.product(list(scene), repeat=len(classes)):
            if all(scene[o] == c for o, c in zip(objects, classes, strict=True)):
                truth[(name, objects)] = True
                soft[(name, objects)] = 1.0

    def look(name, args, table):
        if name in spec["classes"]:
            return scene[args[0]] == name if table is truth else float(scene[args[0]] == name)
        if name in spec["perceived"]:
            value = atoms.get(f"{name}({','.join(args)})" if args else name, 0.0)
            return value >= 0.5 if table is truth else value
        return table.get((name, args), False if table is truth else 0.0)

    heads = [h for h, _, _ in spec["rules"]]
    for head in dict.fromkeys(heads):
        crisp: dict[tuple, bool] = {}
        groups: dict[tuple, list[float]] = {}
        for rule_head, head_vars, body in spec["rules"]:
            if rule_head != head:
                continue
            for key, literals in _substitutions(spec, body, head_vars, scene):
                holds = all(look(n, a, truth) != neg for n, a, neg in literals)
                crisp[key] = crisp.get(key, False) or holds
                product = 1.0
                for n, a, neg in literals:
                    v = look(n, a, soft)
                    product *= 1.0 - v if neg else v
                groups.setdefault(key, []).append(product)
        name = head.split(":")[1] if head.startswith("violation:") else head
        for key, holds in crisp.items():
            truth[(name, key)] = holds
        for key, values in groups.items():
            soft[(name, key)] = _closed_softor(values, gamma_value)
    prolog = {v: truth.get((v, ()), False) for v in spec["violations"]}
    values = {v: soft.get((v, ()), 0.0) for v in spec["violations"]}
    return prolog, values


# ---------------------------------------------------------------------------------------------


@settings(max_examples=150, deadline=None)
@given(st.randoms(use_true_random=False))
def test_crisp_inputs_give_prologs_answer(rng):
    spec = random_spec(rng)
    program = parse_program(spec_text(spec))
    scene = random_scene(rng, spec["classes"])
    atoms = {a: float(rng.random() < 0.5) for a in all_atoms(spec, scene)}
    prolog, _ = reference(spec, scene, atoms)
    values = evaluate(program, scene, atoms)
    assert set(values) == set(spec["violations"])
    for name, holds in prolog.items():
        assert abs(values[name] - float(holds)) <= 1e-6, (name, values, prolog)


@settings(max_examples=150, deadline=None)
@given(st.randoms(use_true_random=False), st.sampled_from([0.01, 0.1, 1.0]))
def test_soft_values_match_brute_force(rng, gamma):
    spec = random_spec(rng)
    program = parse_program(spec_text(spec))
    scene = random_scene(rng, spec["classes"])
    atoms = {a: rng.choice([0.0, 1.0, rng.random(), rng.random()]) for a in all_atoms(spec, scene)}
    _, expected = reference(spec, scene, atoms, gamma)
    values = evaluate(program, scene, atoms, temperature=gamma)
    for name in spec["violations"]:
        assert values[name] == pytest.approx(expected[name], abs=1e-9)
        assert 0.0 <= values[name] <= 1.0


def _random_batch(rng, spec, size):
    program = parse_program(spec_text(spec))
    scenes = [random_scene(rng, spec["classes"]) for _ in range(size)]
    batch = Grounder(program).ground(scenes)
    return program, scenes, batch


@settings(max_examples=60, deadline=None)
@given(st.randoms(use_true_random=False), st.sampled_from([torch.float32, torch.float64]))
def test_graph_and_tensor_reasoners_agree(rng, dtype):
    spec = random_spec(rng)
    program, _, batch = _random_batch(rng, spec, rng.randint(1, 4))
    generator = torch.Generator().manual_seed(rng.randrange(2**31))
    values = torch.rand(batch.num_atoms, generator=generator, dtype=dtype)
    values[torch.rand(batch.num_atoms, generator=generator) < 0.2] = 0.0
    graph = GraphReasoner(program)(batch, values)
    assert graph.shape == (batch.num_scenes, len(program.violations))
    for dense in (TensorReasoner(program), PaddedReasoner(program)):
        torch.testing.assert_close(graph, dense(batch, values), atol=1e-5, rtol=0)


@settings(max_examples=40, deadline=None)
@given(st.randoms(use_true_random=False))
def test_each_scene_is_independent_of_the_batch(rng):
    spec = random_spec(rng)
    program, scenes, batch = _random_batch(rng, spec, 4)
    generator = torch.Generator().manual_seed(rng.randrange(2**31))
    values = torch.rand(batch.num_atoms, dtype=torch.float64, generator=generator)
    together = GraphReasoner(program)(batch, values)
    grounder = Grounder(program)
    for b, scene in enumerate(scenes):
        alone = grounder.ground([scene])
        mine = values[batch.atom_scene == b]
        torch.testing.assert_close(GraphReasoner(program)(alone, mine)[0], together[b])
