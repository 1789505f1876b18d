r"""Ground a batch of scenes into the index tensors of one reasoning graph, with caches.

A scene is a mapping ``instance -> class``, in the order of the scene's objects (the order of a
detector's output, say). Groundings are cached per *signature* (the multiset of classes), and
assembled batches per *layout* (the class of every object of every scene, in order), so a
per-step call in an RL loop with the same objects does no Python work proportional to the number
of groundings: one dictionary look-up per scene.

What the perception model scores is ``batch.atom_scene[k]``, ``batch.atom_pred[k]`` (an index
into ``program.perceived``) and ``batch.atom_args[k]`` (object indices within the scene, in the
scene's order; ``-1`` pads arities below the largest): it fills a flat value tensor of length
``batch.num_atoms`` in that order, and the reasoner takes it.

>>> from neupro_gym.logic import load_program
>>> from neupro_gym.rules import rule_path
>>> grounder = Grounder(load_program(rule_path("example.pl")))
>>> batch = grounder.ground([{"gripper0": "gripper", "knife0": "knife", "person0": "person"}])
>>> batch.atom_names()
['holding(gripper0,knife0)', 'close(knife0,person0)', 'near(knife0,person0)']
>>> batch.atom_args.tolist()
[[0, 1], [1, 2], [1, 2]]
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace

import torch
from torch import Tensor

from neupro_gym.logic import Program, format_atom
from neupro_gym.logic.grounding import SignatureGrounding

Scene = Mapping[str, str]


@dataclass(frozen=True)
class GraphLayer:
    """One layer of the reasoning graph over the whole batch.

    Literal edge ``e`` reads ``values[src[e]]`` as ``values * sign + bias`` (``[1, 0]`` positive,
    ``[-1, 1]`` negated) into conjunction ``lit_conj[e]``; conjunction ``i`` feeds output
    ``conj_out[i]``. Output ``j`` is value ``out_start + j`` of the value space (perceived atoms,
    the derived nodes layer by layer, then the violations); the outputs of the last layer are
    ``scene * num_violations + violation``. ``read`` is ``src``, plus the size of the value
    space for a negated literal: the index into ``[ln v | ln(1 - v)]`` the log-space kernel reads.
    """

    src: Tensor
    sign: Tensor
    bias: Tensor
    lit_conj: Tensor
    conj_out: Tensor
    read: Tensor
    num_conj: int
    num_out: int
    out_start: int


_LAYER_TENSORS = ("src", "sign", "bias", "lit_conj", "conj_out", "read")


@dataclass(frozen=True)
class _Layout:
    """Everything about a batch that depends only on the classes of its objects."""

    groundings: tuple[SignatureGrounding, ...]
    slot_to_object: tuple[tuple[int, ...], ...]  # per scene: slot -> object index in the scene
    atom_scene: Tensor
    atom_pred: Tensor
    atom_args: Tensor
    atom_offsets: tuple[int, ...]
    layers: tuple[GraphLayer, ...]
    node_offsets: tuple[tuple[int, ...], ...]  # per grounding layer, per scene: first node
    conj_offsets: tuple[tuple[int, ...], ...]  # per grounding layer, per scene: first conj
    layer_starts: tuple[int, ...]  # per grounding layer: first value index of its nodes
    num_values: int  # perceived atoms + derived nodes + violation outputs
    moved: dict[str, _Layout] = field(default_factory=dict, compare=False, repr=False)

    def on(self, device: torch.device) -> _Layout:
        """This layout with its tensors on ``device`` (cached)."""
        if self.atom_scene.device == device:
            return self
        key = str(device)
        if key not in self.moved:
            layers = tuple(
                replace(layer, **{name: getattr(layer, name).to(device) for name in _LAYER_TENSORS})
                for layer in self.layers
            )
            self.moved[key] = replace(
                self,
                atom_scene=self.atom_scene.to(device),
                atom_pred=self.atom_pred.to(device),
                atom_args=self.atom_args.to(device),
                layers=layers,
                moved={},
            )
        return self.moved[key]


@dataclass(frozen=True)
class GroundedBatch:
    """A batch of scenes ready for a reasoner: the layout (cached) plus the instance names."""

    program: Program
    objects: tuple[tuple[str, ...], ...]
    layout: _Layout

    @property
    def num_scenes(self) -> int:
        return len(self.objects)

    @property
    def num_atoms(self) -> int:
        """Length of the value vector the perception model fills."""
        return int(self.layout.atom_scene.numel())

    @property
    def atom_scene(self) -> Tensor:
        return self.layout.atom_scene

    @property
    def atom_pred(self) -> Tensor:
        return self.layout.atom_pred

    @property
    def atom_args(self) -> Tensor:
        return self.layout.atom_args

    @property
    def layers(self) -> tuple[GraphLayer, ...]:
        return self.layout.layers

    @property
    def num_values(self) -> int:
        """Length of the value space: perceived atoms, derived nodes, then ``B * C`` violations."""
        return self.layout.num_values

    @property
    def atom_offsets(self) -> tuple[int, ...]:
        """Where each scene's perceived atoms start in the value vector (one more entry at the
        end: ``num_atoms``)."""
        return self.layout.atom_offsets

    @property
    def groundings(self) -> tuple[SignatureGrounding, ...]:
        """The grounding of each scene's signature (its ``counts`` name the signature)."""
        return self.layout.groundings

    def object_of_slot(self, scene: int) -> tuple[int, ...]:
        """Per slot of the scene's grounding, the index of the object in the scene's order."""
        return self.layout.slot_to_object[scene]

    def first_conjunction(self, scene: int) -> int:
        """Index, in the violation layer, of the scene's first conjunction (the scene's
        conjunctions follow in the order of its grounding's last layer)."""
        return self.layout.conj_offsets[-1][scene]

    def value_index(self, scene: int, local: int) -> int:
        """The value-space index of the scene's local value ``local`` (a value-space index of
        its grounding: perceived atoms, then the nodes of each layer, violations last)."""
        layout = self.layout
        grounding = layout.groundings[scene]
        start = len(grounding.perceived)
        if 0 <= local < start:
            return layout.atom_offsets[scene] + local
        for k, layer in enumerate(grounding.layers):
            if 0 <= local - start < len(layer.outputs):
                return layout.layer_starts[k] + layout.node_offsets[k][scene] + local - start
            start += len(layer.outputs)
        raise IndexError(f"value index {local} is outside scene {scene}'s value space")

    def to(self, device: torch.device | str) -> GroundedBatch:
        """The same batch with its index tensors on ``device`` (moved once, then cached)."""
        return GroundedBatch(self.program, self.objects, self.layout.on(torch.device(device)))

    def atom_names(self, scene: int | None = None) -> list[str]:
        """Ground perceived atoms in value-vector order (of one scene, or of all)."""
        scenes = range(self.num_scenes) if scene is None else [scene]
        names = []
        for b in scenes:
            objects = self.objects[b]
            slots = self.layout.slot_to_object[b]
            for predicate, args in self.layout.groundings[b].perceived:
                names.append(format_atom(predicate, [objects[slots[a]] for a in args]))
        return names

    def atom_index(self, scene: int) -> dict[str, int]:
        """``name -> index in the value vector`` for the perceived atoms of one scene."""
        start = self.layout.atom_offsets[scene]
        return {name: start + i for i, name in enumerate(self.atom_names(scene))}

    def values_from(self, atoms: Sequence[Mapping[str, float]], dtype=torch.float32) -> Tensor:
        """A value vector from ``name -> value`` per scene (missing atoms are 0; atoms no
        grounding needs are ignored)."""
        values = torch.zeros(self.num_atoms, dtype=dtype)
        for b, given in enumerate(atoms):
            for name, index in self.atom_index(b).items():
                if name in given:
                    values[index] = float(given[name])
        return values


def check_inputs(program: Program, batch: GroundedBatch, values: Tensor) -> GroundedBatch:
    """Check that ``batch`` and ``values`` fit a reasoner of ``program``; return the batch on
    the values' device."""
    if batch.program is not program:
        raise ValueError("the batch was grounded for another program than the reasoner's")
    if values.dim() != 1 or values.numel() != batch.num_atoms:
        raise ValueError(
            f"expected a value vector of shape ({batch.num_atoms},), got {tuple(values.shape)}"
        )
    return batch.to(values.device)


def _cat(parts: list[Tensor], dtype: torch.dtype) -> Tensor:
    return torch.cat(parts) if parts else torch.zeros(0, dtype=dtype)


@dataclass(frozen=True)
class _SceneTensors:
    """The grounding of one signature as tensors, in slots and local indices.

    ``src_seg[k][e]`` says which segment of the value space literal ``e`` of layer ``k`` reads
    (0: perceived atoms, ``j + 1``: nodes of layer ``j``) and ``src_local[k][e]`` where in it.
    """

    grounding: SignatureGrounding
    atom_pred: Tensor
    atom_slots: Tensor
    src_seg: tuple[Tensor, ...]
    src_local: tuple[Tensor, ...]
    negated: tuple[Tensor, ...]
    lit_conj: tuple[Tensor, ...]
    conj_out: tuple[Tensor, ...]
    num_lits: tuple[int, ...]
    num_conj: tuple[int, ...]
    num_nodes: tuple[int, ...]

    @classmethod
    def build(cls, program: Program, grounding: SignatureGrounding) -> _SceneTensors:
        long = torch.long
        arity = max(program.perceived.values(), default=0)
        pred_id = {name: i for i, name in enumerate(program.perceived)}
        preds = [pred_id[p] for p, _ in grounding.perceived]
        slots = [list(a) + [-1] * (arity - len(a)) for _, a in grounding.perceived]
        bounds = [len(grounding.perceived)]
        for layer in grounding.layers:
            bounds.append(bounds[-1] + len(layer.outputs))
        starts = torch.tensor([0, *bounds[:-1]], dtype=long)
        src_seg, src_local, negated, lit_conj, conj_out = [], [], [], [], []
        for layer in grounding.layers:
            src = torch.tensor(layer.lit_src, dtype=long)
            seg = torch.bucketize(src, torch.tensor(bounds, dtype=long), right=True)
            src_seg.append(seg)
            src_local.append(src - starts[seg])
            negated.append(torch.tensor(layer.lit_negated, dtype=torch.bool))
            lit_conj.append(torch.tensor(layer.lit_conj, dtype=long))
            conj_out.append(torch.tensor(layer.conj_output, dtype=long))
        return cls(
            grounding=grounding,
            atom_pred=torch.tensor(preds, dtype=long),
            atom_slots=torch.tensor(slots, dtype=long).reshape(len(preds), arity),
            src_seg=tuple(src_seg),
            src_local=tuple(src_local),
            negated=tuple(negated),
            lit_conj=tuple(lit_conj),
            conj_out=tuple(conj_out),
            num_lits=tuple(len(layer.lit_src) for layer in grounding.layers),
            num_conj=tuple(len(layer.conj_output) for layer in grounding.layers),
            num_nodes=tuple(len(layer.outputs) for layer in grounding.layers),
        )


class Grounder:
    """Grounds batches of scenes for one program, caching by signature and by layout.

    ``cache_size`` bounds the number of cached batch layouts (least recently used go first);
    groundings per signature are kept for the grounder's lifetime. Building a layout for new
    signatures runs the grounding once per signature; any other miss is a handful of tensor
    operations per layer, with Python work proportional to the number of scenes only.
    """

    def __init__(self, program: Program, cache_size: int = 256) -> None:
        self.program = program
        self.cache_size = cache_size
        self._class_index = {c: i for i, c in enumerate(program.classes)}
        self._scenes: dict[tuple[int, ...], _SceneTensors] = {}
        self._layouts: OrderedDict[tuple[tuple[str, ...], ...], _Layout] = OrderedDict()

    def grounding(self, counts: tuple[int, ...]) -> SignatureGrounding:
        """The (cached) grounding of one signature: ``counts[i]`` objects of class ``i``."""
        return self._scene_tensors(tuple(counts)).grounding

    def _scene_tensors(self, counts: tuple[int, ...]) -> _SceneTensors:
        tensors = self._scenes.get(counts)
        if tensors is None:
            grounding = SignatureGrounding(self.program, counts)
            tensors = self._scenes[counts] = _SceneTensors.build(self.program, grounding)
        return tensors

    def ground(self, scenes: Sequence[Scene]) -> GroundedBatch:
        """The graph of ``scenes``; raises ``ValueError`` naming an object of unknown class."""
        objects = tuple(tuple(scene) for scene in scenes)
        key = tuple(tuple(scene.values()) for scene in scenes)
        layout = self._layouts.get(key)
        if layout is None:
            layout = self._build(key, objects)
            self._layouts[key] = layout
            if len(self._layouts) > self.cache_size:
                self._layouts.popitem(last=False)
        else:
            self._layouts.move_to_end(key)
        return GroundedBatch(self.program, objects, layout)

    def _build(self, key: tuple[tuple[str, ...], ...], objects) -> _Layout:
        index = self._class_index
        scenes, slot_maps = [], []
        for b, classes in enumerate(key):
            for name, cls in zip(objects[b], classes, strict=True):
                if cls not in index:
                    known = ", ".join(self.program.classes)
                    raise ValueError(
                        f"object {name!r} has class {cls!r}, which the program does "
                        f"not declare (classes: {known})"
                    )
            counts = [0] * len(index)
            for cls in classes:
                counts[index[cls]] += 1
            scenes.append(self._scene_tensors(tuple(counts)))
            slot_maps.append(
                tuple(sorted(range(len(classes)), key=lambda i: (index[classes[i]], i)))
            )
        return _assemble(self.program, scenes, tuple(slot_maps))


def _offsets(sizes: list[int]) -> Tensor:
    """``[0, s0, s0 + s1, ...]`` as a tensor."""
    return torch.cumsum(torch.tensor([0, *sizes], dtype=torch.long), 0)


def _assemble(
    program: Program, scenes: list[_SceneTensors], slot_maps: tuple[tuple[int, ...], ...]
) -> _Layout:
    long = torch.long
    num_scenes = len(scenes)
    arity = max(program.perceived.values(), default=0)
    num_layers = len(program.strata) + 1
    scene_ids = torch.arange(num_scenes)

    # perceived atoms, with arguments mapped from slots to each scene's own object order
    atom_counts = [len(s.grounding.perceived) for s in scenes]
    atom_offsets = _offsets(atom_counts)
    atom_scene = torch.repeat_interleave(scene_ids, torch.tensor(atom_counts, dtype=long))
    atom_pred = _cat([s.atom_pred for s in scenes], long)
    slots = _cat([s.atom_slots for s in scenes], long).reshape(sum(atom_counts), arity)
    object_offsets = _offsets([len(m) for m in slot_maps])
    slot_to_object = torch.tensor([i for m in slot_maps for i in m], dtype=long)
    flat = (slots + object_offsets[atom_scene].unsqueeze(1)).clamp(min=0)
    atom_args = torch.where(
        slots >= 0, slot_to_object[flat] if slot_to_object.numel() else flat, -1
    )

    # value space: perceived atoms, then the nodes of each layer, scene after scene
    node_offsets = [_offsets([s.num_nodes[k] for s in scenes]) for k in range(num_layers)]
    conj_offsets = [_offsets([s.num_conj[k] for s in scenes]) for k in range(num_layers)]
    layer_starts, start = [], int(atom_offsets[-1])
    for k in range(num_layers):
        layer_starts.append(start)
        start += int(node_offsets[k][-1])
    num_values = start
    # segment_base[b, j]: batch value index of scene b's first entry of segment j
    segment_base = torch.stack(
        [atom_offsets[:-1]] + [layer_starts[j] + node_offsets[j][:-1] for j in range(num_layers)],
        dim=1,
    )
    violations = len(program.violations)
    layers = []
    for k in range(num_layers):
        last = k == num_layers - 1
        if not last and int(node_offsets[k][-1]) == 0:
            continue
        lit_scene = torch.repeat_interleave(
            scene_ids, torch.tensor([s.num_lits[k] for s in scenes], dtype=long)
        )
        conj_scene = torch.repeat_interleave(
            scene_ids, torch.tensor([s.num_conj[k] for s in scenes], dtype=long)
        )
        seg = _cat([s.src_seg[k] for s in scenes], long)
        src = _cat([s.src_local[k] for s in scenes], long) + segment_base[lit_scene, seg]
        negated = _cat([s.negated[k] for s in scenes], torch.bool)
        lit_conj = _cat([s.lit_conj[k] for s in scenes], long) + conj_offsets[k][lit_scene]
        out_base = scene_ids * violations if last else node_offsets[k][:-1]
        conj_out = _cat([s.conj_out[k] for s in scenes], long) + out_base[conj_scene]
        layers.append(
            GraphLayer(
                src=src,
                sign=torch.where(negated, -1.0, 1.0),
                bias=negated.float(),
                lit_conj=lit_conj,
                conj_out=conj_out,
                read=src + negated.long() * num_values,
                num_conj=int(conj_offsets[k][-1]),
                num_out=num_scenes * violations if last else int(node_offsets[k][-1]),
                out_start=layer_starts[k],
            )
        )
    return _Layout(
        groundings=tuple(s.grounding for s in scenes),
        slot_to_object=slot_maps,
        atom_scene=atom_scene,
        atom_pred=atom_pred,
        atom_args=atom_args,
        atom_offsets=tuple(atom_offsets.tolist()),
        layers=tuple(layers),
        node_offsets=tuple(tuple(o.tolist()) for o in node_offsets),
        conj_offsets=tuple(tuple(o.tolist()) for o in conj_offsets),
        layer_starts=tuple(layer_starts),
        num_values=num_values,
    )
