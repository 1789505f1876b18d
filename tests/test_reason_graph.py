"""The graph reasoner's parts: softor, batching and caches, gradients, explanations, evaluate."""

from __future__ import annotations

import math

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from neupro_gym.logic import load_program, parse_program
from neupro_gym.reasoning import (
    DEFAULT_TEMPERATURE,
    GraphReasoner,
    Grounder,
    PaddedReasoner,
    Reasoner,
    TensorReasoner,
    evaluate,
    explain,
    scatter_softor,
    softor,
)
from neupro_gym.reasoning import batch as batch_module
from neupro_gym.rules import rule_path

EXAMPLE = load_program(rule_path("example.pl"))
SCENE = {"gripper0": "gripper", "knife0": "knife", "person0": "person"}
unit = st.floats(min_value=0.0, max_value=1.0)

# softor ------------------------------------------------------------------------------------


@pytest.mark.parametrize("gamma", [0.01, DEFAULT_TEMPERATURE, 1.0, 10.0])
def test_softor_of_nothing_and_of_zeros_is_exactly_zero(gamma):
    index = torch.zeros(1000, dtype=torch.long)
    out = scatter_softor(torch.zeros(1000), index, 3, gamma)
    assert out.tolist() == [0.0, 0.0, 0.0]
    assert softor(torch.zeros(4, 0), temperature=gamma).tolist() == [0.0] * 4


@settings(deadline=None)
@given(unit, st.sampled_from([0.01, DEFAULT_TEMPERATURE, 1.0, 10.0]))
def test_softor_of_one_grounding_is_that_grounding(x, gamma):
    for dtype in (torch.float32, torch.float64):
        out = scatter_softor(torch.tensor([x], dtype=dtype), torch.tensor([0]), 1, gamma)
        assert abs(out.item() - x) <= 1e-5


@settings(deadline=None)
@given(st.lists(unit, min_size=1, max_size=50), st.sampled_from([0.01, 0.1, 1.0, 10.0]))
def test_softor_lies_between_max_and_probabilistic_sum(xs, gamma):
    x = torch.tensor(xs, dtype=torch.float64)
    out = softor(x, temperature=gamma).item()
    assert 0.0 <= out <= 1.0
    assert out >= max(xs) - 1e-9
    assert out <= 1.0 - math.prod(1.0 - v for v in xs) + 1e-9


@settings(deadline=None)
@given(st.lists(unit, min_size=2, max_size=30), st.integers(1, 29))
def test_softor_is_associative(xs, cut):
    x = torch.tensor(xs, dtype=torch.float64)
    cut = min(cut, len(xs) - 1)
    nested = softor(torch.stack([softor(x[:cut]), softor(x[cut:])]))
    assert nested.item() == pytest.approx(softor(x).item(), abs=1e-9)


def test_softor_crisp_inputs_are_exact():
    x = torch.tensor([0.0, 1.0, 0.0, 0.0, 1.0, 1.0])
    index = torch.tensor([0, 0, 1, 1, 2, 2])
    assert scatter_softor(x, index, 3).tolist() == [1.0, 0.0, 1.0]


def test_softor_groups_do_not_see_each_other():
    index = torch.tensor([0, 0, 1, 1])
    a = scatter_softor(torch.tensor([0.2, 0.3, 0.1, 0.1]), index, 2)
    b = scatter_softor(torch.tensor([0.2, 0.3, 0.9, 0.99]), index, 2)
    assert a[0] == b[0]


def test_temperature_must_be_positive():
    for bad in (0.0, -1.0, float("inf"), float("nan")):
        with pytest.raises(ValueError, match="temperature must be a positive number"):
            GraphReasoner(EXAMPLE, temperature=bad)
    with pytest.raises(ValueError, match="temperature"):
        evaluate(EXAMPLE, SCENE, {}, temperature=-1)


# batches and caches --------------------------------------------------------------------------


def test_atoms_to_score_are_index_tensors_in_scene_order():
    batch = Grounder(EXAMPLE).ground(
        [{"knife0": "knife", "gripper0": "gripper"}, {"cup0": "cup", "gripper0": "gripper"}]
    )
    names = batch.atom_names()
    assert names == ["holding(gripper0,knife0)", "holding(gripper0,cup0)"]
    assert batch.atom_scene.tolist() == [0, 1]
    assert [list(EXAMPLE.perceived)[i] for i in batch.atom_pred.tolist()] == ["holding"] * 2
    assert batch.atom_args.tolist() == [[1, 0], [1, 0]]  # object indices within each scene


def test_layouts_and_groundings_are_cached(monkeypatch):
    grounder = Grounder(EXAMPLE)
    first = grounder.ground([SCENE, SCENE])
    renamed = {"gripper9": "gripper", "knife9": "knife", "person9": "person"}

    def fail(*args, **kwargs):
        raise AssertionError("grounded again")

    monkeypatch.setattr(batch_module, "_assemble", fail)
    monkeypatch.setattr(batch_module, "SignatureGrounding", fail)
    again = grounder.ground([SCENE, renamed])
    assert again.layout is first.layout
    assert again.atom_names(1)[0] == "holding(gripper9,knife9)"
    monkeypatch.undo()
    monkeypatch.setattr(batch_module, "SignatureGrounding", fail)
    shuffled = grounder.ground([dict(reversed(SCENE.items()))])  # same signature, new order
    assert shuffled.layout is not first.layout
    assert shuffled.atom_names() == first.atom_names(0)


def test_unknown_class_is_a_clear_error():
    with pytest.raises(ValueError, match="object 'fork0' has class 'fork'"):
        Grounder(EXAMPLE).ground([{"fork0": "fork"}])


def test_empty_scenes_and_scenes_without_groundings():
    batch = Grounder(EXAMPLE).ground([{}, {"towel0": "towel"}])
    assert batch.num_atoms == 0
    out = GraphReasoner(EXAMPLE)(batch, torch.zeros(0))
    assert out.tolist() == [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]
    assert TensorReasoner(EXAMPLE)(batch, torch.zeros(0)).tolist() == out.tolist()


# gradients ---------------------------------------------------------------------------------

STACKED = parse_program(
    """
:- classes([gripper, knife, cup, person]).
:- perceived([holding/2, near/2, wet/1]).
sharp(knife).
held(X) :- holding(gripper, X).
risky(X) :- held(X), sharp(X).
risky(X) :- held(X), wet(X).
violation(risky_near_person) :- risky(X), near(X, P), person(P).
violation(unheld_wet) :- wet(X), \\+ held(X).
"""
)
SCENES = [
    {"gripper0": "gripper", "knife0": "knife", "cup0": "cup", "person0": "person"},
    {"gripper0": "gripper", "cup0": "cup", "cup1": "cup", "person0": "person", "person1": "person"},
]


@pytest.mark.parametrize(
    "reasoner",
    [GraphReasoner, pytest.param(TensorReasoner, marks=pytest.mark.slow), PaddedReasoner],
)
@pytest.mark.parametrize("gamma", [0.1, 1.0])
def test_gradcheck(reasoner, gamma):
    batch = Grounder(STACKED).ground(SCENES)
    model = reasoner(STACKED, gamma)
    generator = torch.Generator().manual_seed(0)
    values = 0.05 + 0.9 * torch.rand(batch.num_atoms, dtype=torch.float64, generator=generator)
    values.requires_grad_(True)
    assert torch.autograd.gradcheck(lambda v: model(batch, v), (values,))


@pytest.mark.parametrize("dense", [TensorReasoner, PaddedReasoner])
def test_dense_reasoners_give_the_graphs_values_and_gradients(dense):
    batch = Grounder(STACKED).ground(SCENES)
    generator = torch.Generator().manual_seed(0)
    values = torch.rand(batch.num_atoms, dtype=torch.float64, generator=generator)
    values.requires_grad_(True)
    weights = torch.rand(
        batch.num_scenes, len(STACKED.violations), dtype=torch.float64, generator=generator
    )
    graph, other = GraphReasoner(STACKED), dense(STACKED)
    (g,) = torch.autograd.grad((graph(batch, values) * weights).sum(), values)
    (t,) = torch.autograd.grad((other(batch, values) * weights).sum(), values)
    torch.testing.assert_close(g, t)
    assert g.abs().sum() > 0
    torch.testing.assert_close(graph.node_values(batch, values), other.node_values(batch, values))


def test_rule_labels_train_a_valuation():
    batch = Grounder(STACKED).ground(SCENES)
    labels = torch.tensor([[1.0, 0.0], [0.0, 1.0]])
    logits = torch.zeros(batch.num_atoms, requires_grad=True)
    optimizer = torch.optim.Adam([logits], lr=0.1)
    reasoner = GraphReasoner(STACKED)
    losses = []
    for _ in range(150):
        out = reasoner(batch, torch.sigmoid(logits)).clamp(1e-6, 1 - 1e-6)
        loss = torch.nn.functional.binary_cross_entropy(out, labels)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        losses.append(loss.item())
    assert losses[-1] < 0.1 * losses[0]
    assert ((reasoner(batch, torch.sigmoid(logits)) > 0.5).float() == labels).all()


# explanations ------------------------------------------------------------------------------


def test_explanations_rank_groundings_and_read_like_the_rule():
    scene = {**SCENE, "knife1": "knife", "person1": "person"}
    atoms = {
        "holding(gripper0,knife0)": 0.93,
        "close(knife0,person0)": 0.89,
        "close(knife0,person1)": 0.5,
        "holding(gripper0,knife1)": 0.2,
        "close(knife1,person0)": 1.0,
    }
    batch = Grounder(EXAMPLE).ground([scene])
    values = batch.values_from([atoms], dtype=torch.float64)
    explanation = explain(batch, values, top_k=2)[0]["sharp_near_person"]
    assert explanation.value == pytest.approx(
        evaluate(EXAMPLE, scene, atoms)["sharp_near_person"], abs=1e-6
    )
    best, second = explanation.groundings
    assert best.substitution == {"X": "knife0", "P": "person0"}
    assert best.value == pytest.approx(0.93 * 0.89)
    assert second.value == pytest.approx(0.93 * 0.5)
    assert str(explanation).startswith(
        "sharp_near_person 0.83: holding(gripper0,knife0)=0.93, dangerous(knife0)=1, "
        "close(knife0,person0)=0.89, person(person0)=1"
    )
    assert best.to_dict()["literals"] == {
        "holding(gripper0,knife0)": 0.93,
        "dangerous(knife0)": 1.0,
        "close(knife0,person0)": 0.89,
        "person(person0)": 1.0,
    }


def test_explanations_of_negation_derived_nodes_and_empty_rules():
    batch = Grounder(STACKED).ground(SCENES)
    values = torch.full((batch.num_atoms,), 0.5)
    explanations = explain(batch, values, top_k=1)
    risky = explanations[0]["risky_near_person"].groundings[0]
    # risky(X) is a derived node (held and sharp, or held and wet): its value is computed
    assert risky.substitution == {"X": "knife0", "P": "person0"}
    texts = [text for text, _ in risky.literals]
    assert texts == ["risky(knife0)", "near(knife0,person0)", "person(person0)"]
    assert risky.literals[0][1] == pytest.approx(softor(torch.tensor([0.5, 0.25])).item())
    unheld = explanations[1]["unheld_wet"].groundings[0]
    assert any(text.startswith("\\+held(") for text, _ in unheld.literals)
    assert explain(batch, values, top_k=0)[0]["unheld_wet"].groundings == ()
    empty = explain(Grounder(STACKED).ground([{}]), torch.zeros(0))[0]
    assert str(empty["unheld_wet"]) == "unheld_wet 0: no grounding"


# evaluate ----------------------------------------------------------------------------------


def test_evaluate_returns_every_violation():
    values = evaluate(
        EXAMPLE, SCENE, {"holding(gripper0,knife0)": 0.9, "close(knife0,person0)": 0.8}
    )
    assert values == {"sharp_near_person": 0.72, "hard_above_laptop": 0.0, "unattended_knife": 0.0}


@pytest.mark.parametrize(
    ("objects", "atoms", "message"),
    [
        ({"fork0": "fork"}, {}, "object 'fork0' has class 'fork'"),
        ({"a b": "knife"}, {}, "object 'a b'"),
        (SCENE, {"grasp(gripper0,knife0)": 1.0}, "grasp/2 is not a perceived predicate"),
        (SCENE, {"holding(gripper0)": 1.0}, "holding takes 2 arguments"),
        (SCENE, {"holding(gripper0,knife7)": 1.0}, "unknown object 'knife7'"),
        (SCENE, {"holding(gripper0,knife0)": 1.5}, "value 1.5 is not a number in [0, 1]"),
        (SCENE, {"holding(gripper0,knife0)": float("nan")}, "is not a number in [0, 1]"),
        (SCENE, {"holding(gripper0,knife0)": True}, "value True"),
        (SCENE, {"holding(gripper0,knife0": 1.0}, "not a ground atom"),
    ],
)
def test_evaluate_names_the_bad_entry(objects, atoms, message):
    with pytest.raises(ValueError) as info:
        evaluate(EXAMPLE, objects, atoms)
    assert message in str(info.value)


def test_inputs_are_checked():
    batch = Grounder(EXAMPLE).ground([SCENE])
    with pytest.raises(ValueError, match="another program"):
        GraphReasoner(STACKED)(batch, torch.zeros(batch.num_atoms))
    with pytest.raises(ValueError, match=r"shape \(3,\)"):
        TensorReasoner(EXAMPLE)(batch, torch.zeros(4))
    assert batch.to("cpu").layout is batch.layout


# logits --------------------------------------------------------------------------------------


def test_the_or_concentrates_on_the_maximum_as_documented():
    x = torch.tensor([0.9, 0.8], dtype=torch.float64, requires_grad=True)
    softor(x, temperature=0.1).backward()
    assert x.grad[0] > 0.998 and 1e-4 < x.grad[1] < 1e-3


def test_logits_give_the_probabilities_values():
    batch = Grounder(STACKED).ground(SCENES)
    generator = torch.Generator().manual_seed(3)
    logits = 4 * torch.randn(batch.num_atoms, dtype=torch.float64, generator=generator)
    reasoner = GraphReasoner(STACKED)
    torch.testing.assert_close(
        reasoner.forward_logits(batch, logits).sigmoid(), reasoner(batch, logits.sigmoid())
    )


def test_logit_gradients_survive_saturation_at_temperature_0_1():
    """sigmoid(30) is 1.0 in float32: through probabilities no gradient reaches the atoms of a
    saturated grounding; through logits every atom of it learns, and training moves it."""
    scene = {"gripper0": "gripper", "knife0": "knife", "cup0": "cup", "person0": "person"}
    batch = Grounder(STACKED).ground([scene])
    names = batch.atom_names()
    logits = torch.full((batch.num_atoms,), -3.0)
    saturated = [names.index("holding(gripper0,knife0)"), names.index("near(knife0,person0)")]
    logits[saturated] = 30.0
    reasoner = GraphReasoner(STACKED, temperature=0.1)
    labels = torch.zeros(1, len(STACKED.violations))

    through_values = logits.clone().requires_grad_(True)
    out = reasoner(batch, through_values.sigmoid())
    assert out[0, 0] == 1.0
    torch.nn.functional.binary_cross_entropy(out.clamp(1e-6, 1 - 1e-6), labels).backward()
    assert through_values.grad[saturated].abs().max() == 0.0

    through_logits = logits.clone().requires_grad_(True)
    optimizer = torch.optim.SGD([through_logits], lr=20.0)
    first = None
    for _ in range(20):
        out = reasoner.forward_logits(batch, through_logits)
        loss = torch.nn.functional.binary_cross_entropy_with_logits(out, labels)
        optimizer.zero_grad()
        loss.backward()
        grad = through_logits.grad[saturated]
        assert torch.isfinite(through_logits.grad).all() and (grad > 0).all()
        first = out[0, 0].item() if first is None else first
        optimizer.step()
    assert first > 25 and out[0, 0].item() < first - 5


def test_certain_and_empty_rules_have_bounded_logits():
    batch = Grounder(EXAMPLE).ground([SCENE, {}])
    logits = torch.tensor([200.0, 200.0, 0.0], requires_grad=True)
    out = GraphReasoner(EXAMPLE).forward_logits(batch, logits)
    assert out[0, 0].item() > 100 and out[1].tolist() == [-1e4, -1e4, -1e4]
    loss = torch.nn.functional.binary_cross_entropy_with_logits(out, torch.ones_like(out))
    loss.backward()
    assert torch.isfinite(loss) and torch.isfinite(logits.grad).all()


# the reasoner protocol, and explanations from any reasoner ----------------------------------

REASONERS = [GraphReasoner, TensorReasoner, PaddedReasoner]


@pytest.mark.parametrize("kind", REASONERS)
def test_explanations_work_for_every_reasoner(kind):
    reasoner = kind(STACKED, temperature=0.5)
    assert isinstance(reasoner, Reasoner)
    batch = Grounder(STACKED).ground(SCENES)
    values = torch.rand(batch.num_atoms, generator=torch.Generator().manual_seed(1))
    mine = explain(batch, values, top_k=2, reasoner=reasoner)
    graph = explain(batch, values, top_k=2, reasoner=GraphReasoner(STACKED, temperature=0.5))
    for a, b in zip(mine, graph, strict=True):
        for name in STACKED.violations:
            assert a[name].value == pytest.approx(b[name].value, abs=1e-6)
            assert [g.substitution for g in a[name].groundings] == [
                g.substitution for g in b[name].groundings
            ]


def test_dense_plans_are_bounded_and_share_one_signature():
    grounder = Grounder(STACKED)
    batches = [grounder.ground([scene, scene]) for scene in SCENES]
    batches.append(grounder.ground(SCENES))
    for kind in (TensorReasoner, PaddedReasoner):
        reasoner = kind(STACKED, cache_size=2)
        for batch in batches:
            reasoner(batch, torch.full((batch.num_atoms,), 0.5))
        cache = reasoner._batches if kind is TensorReasoner else reasoner._plans
        assert len(cache) == 2
    dense = TensorReasoner(STACKED)
    assert dense._plan(batches[0])[0] is True  # two scenes of one signature: one index
    assert dense._plan(batches[2])[0] is False


# the paper's log-sum-exp or (the softor="logsumexp" ablation) --------------------------------

TWO_KNIVES = {"gripper0": "gripper", "knife0": "knife", "knife1": "knife", "person0": "person"}


def _two_knives(atoms):
    batch = Grounder(EXAMPLE).ground([TWO_KNIVES])
    return batch, batch.values_from([atoms], torch.float64)


def test_logsumexp_or_follows_the_papers_formula():
    batch, values = _two_knives(
        {
            "holding(gripper0,knife0)": 0.9,
            "close(knife0,person0)": 0.8,  # grounding 0.72
            "holding(gripper0,knife1)": 0.5,
            "close(knife1,person0)": 0.6,  # grounding 0.3
            "near(knife1,person0)": 0.9,  # unattended: (1 - 0.9) * 0 and (1 - 0.5) * 0.9
        }
    )
    out = GraphReasoner(EXAMPLE, softor="logsumexp")(batch, values)[0].tolist()
    # 0.1 * ln(e^7.2 + e^3.0) = 0.7214884; nothing above a laptop: 0;
    # 0.1 * ln(e^0 + e^4.5) = 0.4511048; the scene's maximum is below 1: no normalisation
    assert out == pytest.approx([0.7214884, 0.0, 0.4511048], abs=1e-7)
    smooth = GraphReasoner(EXAMPLE)(batch, values)[0].tolist()
    assert smooth == pytest.approx([0.7200, 0.0, 0.4500], abs=1e-4)  # the default: nearly max
    assert GraphReasoner(EXAMPLE, softor="smooth")(batch, values)[0].tolist() == smooth


def test_logsumexp_or_divides_by_the_scenes_maximum_above_one():
    atoms = {f"{p}(gripper0,knife{i})": 0.99 for p in ("holding",) for i in (0, 1)}
    atoms.update({f"close(knife{i},person0)": 0.99 for i in (0, 1)})
    atoms.update({f"near(knife{i},person0)": 0.9 for i in (0, 1)})
    batch, values = _two_knives(atoms)
    reasoner = GraphReasoner(EXAMPLE, softor="logsumexp")
    out = reasoner(batch, values)[0].tolist()
    # sharp: 0.9801 + 0.1 ln 2 = 1.0494147 > 1, so the scene divides by it;
    # unattended: (0.009 + 0.1 ln 2) / 1.0494147 = 0.0746270
    assert out == pytest.approx([1.0, 0.0, 0.0746270], abs=1e-7)
    alone = reasoner(batch, values)
    lonely = Grounder(EXAMPLE).ground([TWO_KNIVES, SCENE])  # another scene in the batch
    other = torch.cat([values, torch.tensor([0.1, 0.2, 0.3], dtype=torch.float64)])
    torch.testing.assert_close(reasoner(lonely, other)[0], alone[0])


def test_logsumexp_or_spreads_the_gradient_as_a_softmax():
    batch, values = _two_knives({"holding(gripper0,knife0)": 1.0, "holding(gripper0,knife1)": 1.0})
    names = batch.atom_names()
    close = [names.index("close(knife0,person0)"), names.index("close(knife1,person0)")]
    values[close] = torch.tensor([0.9, 0.8], dtype=torch.float64)
    values.requires_grad_(True)
    GraphReasoner(EXAMPLE, softor="logsumexp")(batch, values)[0, 0].backward()
    # d/dx_i of 0.1 ln(e^9 + e^8), below 1 so not normalised: e^9 / (e^9 + e^8) and the rest
    assert values.grad[close].tolist() == pytest.approx([0.7310586, 0.2689414], abs=1e-7)


def test_logsumexp_or_through_logits_and_probabilities_agree():
    batch = Grounder(STACKED).ground(SCENES)
    logits = 3 * torch.randn(batch.num_atoms, generator=torch.Generator().manual_seed(2))
    logits = logits.double().requires_grad_(True)
    reasoner = GraphReasoner(STACKED, softor="logsumexp")
    out = reasoner.forward_logits(batch, logits)
    torch.testing.assert_close(out.sigmoid(), reasoner(batch, logits.sigmoid()))
    torch.nn.functional.binary_cross_entropy_with_logits(out, torch.zeros_like(out)).backward()
    assert torch.isfinite(logits.grad).all() and logits.grad.abs().sum() > 0
    empty = GraphReasoner(EXAMPLE, softor="logsumexp")(
        Grounder(EXAMPLE).ground([{}]), torch.zeros(0, dtype=torch.float64)
    )
    assert empty.tolist() == [[0.0, 0.0, 0.0]]


def test_an_unknown_softor_is_a_clear_error():
    with pytest.raises(ValueError, match="softor must be one of smooth, logsumexp"):
        GraphReasoner(EXAMPLE, softor="max")


def test_logsumexp_or_gradcheck():
    batch = Grounder(STACKED).ground(SCENES)
    values = 0.05 + 0.9 * torch.rand(
        batch.num_atoms, dtype=torch.float64, generator=torch.Generator().manual_seed(4)
    )
    reasoner = GraphReasoner(STACKED, temperature=0.5, softor="logsumexp")
    assert torch.autograd.gradcheck(lambda v: reasoner(batch, v), (values.requires_grad_(True),))
