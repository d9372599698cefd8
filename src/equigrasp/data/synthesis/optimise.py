"""RMSProp with simulated annealing and contact resampling (DexGraspNet's ``Annealing`` optimiser).

One step, for all B grasps of one object at once:

1. ``s = step_size * decay^(k // step_size_period)``; ``v = mu * mean_B(g^2) + (1 - mu) v``;
   ``x' = x - s g / (sqrt(v) + 1e-6)`` on ``x = (translation, rotation coordinates, joints)``.
2. Each of the M contact indices is redrawn uniformly over the C candidates with probability
   ``switch_probability``.
3. Energy and gradient at ``(x', contacts')``; each grasp accepts with the Metropolis rule
   (:func:`metropolis_accept`) at ``T = T0 * decay^(k // annealing_period)``; rejected grasps
   keep their old pose, contacts, energy and gradient.

Every random draw comes from the caller's ``torch.Generator``.

``synthesise(..., start=grasps)`` starts from given grasps instead of DexGraspNet's
initialisation (refining a learned model's samples, :mod:`equigrasp.methods.refine`; a flywheel
build's retrieved grasps, :mod:`equigrasp.data.synthesis.flywheel`); each then starts with the M
contact candidates nearest to the object surface. ``config.first_step`` starts the schedule
part-way (the temperature and step size of that step), for such a start.

Early rejection (``config.prune_steps``, ``prune_keep``): before each of those steps only the
``ceil(prune_keep * B)`` candidates of lowest energy go on (ties: the earlier candidate), in their
original order; :attr:`SynthesisResult.kept` says which. The RMSProp average stays what it was.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import torch

from equigrasp.data.synthesis.config import SynthesisConfig
from equigrasp.data.synthesis.energy import (
    TERM_NAMES,
    SynthesisProblem,
    energy_terms,
    total_energy,
)
from equigrasp.data.synthesis.init import initial_poses
from equigrasp.errors import InvalidInputError, require
from equigrasp.geometry.so3 import (
    exp,
    log,
    matrix_to_rot6d,
    require_generator,
    rot6d_to_matrix,
)
from equigrasp.grasp import Grasp
from equigrasp.hands.model import HandModel
from equigrasp.objects.model import ObjectModel


@dataclass
class SynthesisState:
    """Optimiser state of B grasps: x (B, 3 + r + K) = (translation, rotation coords, joints),
    contact_index (B, M), terms (name -> (B,)), energy (B,), grad (B, D), ema (D,) RMSProp average."""

    x: torch.Tensor
    contact_index: torch.Tensor
    terms: dict[str, torch.Tensor]
    energy: torch.Tensor
    grad: torch.Tensor
    ema: torch.Tensor

    def select(self, rows: torch.Tensor) -> SynthesisState:
        """The state of the candidates ``rows`` (B',) only (the RMSProp average is shared)."""
        return SynthesisState(self.x[rows], self.contact_index[rows], {n: t[rows] for n, t in self.terms.items()},
                              self.energy[rows], self.grad[rows], self.ema)


@dataclass(frozen=True)
class SynthesisResult:
    """Final grasps and the log of a run.

    rotation (B, 3, 3), translation (B, 3): T_object_root; joints (B, K); contact_index (B, M);
    terms: name -> (B,) final unweighted terms; energy (B,) final weighted total;
    history: name -> (iterations - first_step + 1,) batch-mean (over the candidates still
    running) of each term, ``"total"`` and (per step) ``"accept"`` (fraction accepted); seconds:
    wall time of the optimisation loop; kept: (B,) long, the index of each row in the initial
    batch (all of ``range(batch_size)`` unless early rejection dropped some).
    """

    rotation: torch.Tensor
    translation: torch.Tensor
    joints: torch.Tensor
    contact_index: torch.Tensor
    terms: dict[str, torch.Tensor]
    energy: torch.Tensor
    history: dict[str, torch.Tensor]
    seconds: float
    timings: dict[str, float] = field(default_factory=dict)
    kept: torch.Tensor | None = None


def synthesis_device(name: str | torch.device) -> torch.device:
    """``"cpu"``, ``"cuda"`` or ``"cuda:N"`` as a torch.device; a clear error where torch sees no
    such device (the CPU is the reference: every test runs there)."""
    try:
        device = torch.device(name)
    except (RuntimeError, TypeError):
        raise InvalidInputError(f"device {name!r} is not a torch device; use cpu or cuda[:N]") from None
    if device.type not in ("cpu", "cuda"):
        raise InvalidInputError(f"synthesis runs on cpu or cuda[:N], got {name!r}")
    if device.type == "cuda" and not torch.cuda.is_available():
        raise InvalidInputError(f"device {name!r}: torch finds no CUDA device here (torch.cuda.is_available() is "
                                "False: no GPU, or a CPU-only torch build); use --device cpu")
    if device.type == "cuda" and (device.index or 0) >= torch.cuda.device_count():
        raise InvalidInputError(f"device {name!r}: torch sees {torch.cuda.device_count()} CUDA device(s)")
    return device


def lowest_energy(energy: torch.Tensor, keep: float) -> torch.Tensor:
    """(ceil(keep * B),) long: the rows of the lowest ``energy`` (B,), in increasing row order
    (ties go to the earlier row)."""
    require(0.0 < keep <= 1.0, f"keep must be in (0, 1], got {keep!r}")
    n = math.ceil(keep * energy.shape[0] - 1e-9)
    return torch.sort(torch.argsort(energy, stable=True)[:n]).values


def temperature_at(step: int, config: SynthesisConfig) -> float:
    """Annealing temperature ``T0 * decay^(step // annealing_period)``."""
    return config.starting_temperature * config.temperature_decay ** (step // config.annealing_period)


def step_size_at(step: int, config: SynthesisConfig) -> float:
    """RMSProp step ``step_size * decay^(step // step_size_period)``."""
    return config.step_size * config.temperature_decay ** (step // config.step_size_period)


def metropolis_accept(energy_old: torch.Tensor, energy_new: torch.Tensor, temperature: float,
                      generator: torch.Generator) -> torch.Tensor:
    """(B,) bool: accept with probability ``min(1, exp((E_old - E_new) / T))`` (one uniform per grasp)."""
    require_generator(generator, "metropolis_accept")
    if not temperature > 0:
        raise InvalidInputError(f"temperature must be > 0, got {temperature!r}")
    u = torch.rand(energy_old.shape, generator=generator, dtype=energy_old.dtype).to(energy_old.device)
    return u < torch.exp((energy_old - energy_new) / temperature)


def resample_contacts(contact_index: torch.Tensor, num_candidates: int, probability: float,
                      generator: torch.Generator) -> torch.Tensor:
    """(B, M): each index redrawn uniformly in [0, num_candidates) with ``probability``."""
    require_generator(generator, "resample_contacts")
    switch = torch.rand(contact_index.shape, generator=generator) < probability
    fresh = torch.randint(num_candidates, contact_index.shape, generator=generator)
    return torch.where(switch.to(contact_index.device), fresh.to(contact_index.device), contact_index)


def encode(rotation: torch.Tensor, translation: torch.Tensor, joints: torch.Tensor, config: SynthesisConfig) -> torch.Tensor:
    """(B, 3 + r + K) optimisation coordinates of T_object_root and joints."""
    rot = matrix_to_rot6d(rotation) if config.rotation == "rot6d" else log(rotation)
    return torch.cat([translation, rot, joints], dim=-1)


def decode(x: torch.Tensor, config: SynthesisConfig) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Inverse of :func:`encode`: rotation (B, 3, 3) exactly in SO(3), translation (B, 3), joints (B, K)."""
    r = config.rotation_dim
    rot = x[:, 3:3 + r]
    rotation = rot6d_to_matrix(rot) if config.rotation == "rot6d" else exp(rot)
    return rotation, x[:, :3], x[:, 3 + r:]


def evaluate(problem: SynthesisProblem, x: torch.Tensor, contact_index: torch.Tensor,
             timings: dict[str, float] | None = None):
    """Terms (name -> (B,), detached), weighted total (B,) and its gradient (B, D) at ``x``."""
    x = x.detach().requires_grad_(True)
    start = time.perf_counter()
    rotation, translation, joints = decode(x, problem.config)
    pose = problem.hand.pose(rotation, translation, joints)
    if timings is not None:
        timings["fk"] = timings.get("fk", 0.0) + time.perf_counter() - start
    terms = energy_terms(problem, pose, joints, contact_index, timings)
    total = total_energy(terms, problem.config.weights)
    start = time.perf_counter()
    (grad,) = torch.autograd.grad(total.sum(), x)
    if timings is not None:
        timings["backward"] = timings.get("backward", 0.0) + time.perf_counter() - start
    return {n: t.detach() for n, t in terms.items()}, total.detach(), grad


def initial_state(problem: SynthesisProblem, generator: torch.Generator, dtype: torch.dtype = torch.float32,
                  timings: dict[str, float] | None = None, start: Grasp | None = None) -> SynthesisState:
    """Initial poses (:func:`~equigrasp.data.synthesis.init.initial_poses`) with uniform contacts,
    or the grasps ``start`` with their nearest contacts; energy and gradient there."""
    cfg = problem.config
    num_candidates = problem.hand.contact_link_index.shape[0]
    if start is None:
        rotation, translation, joints = initial_poses(problem.hand, problem.obj, cfg, generator)
        contact_index = torch.randint(num_candidates, (cfg.batch_size, cfg.num_contacts), generator=generator)
    else:
        rotation, translation, joints = (v.double() for v in (start.rotation, start.translation, start.joints))
        contact_index = nearest_contacts(problem, rotation, translation, joints)
    x = encode(rotation, translation, joints, cfg).to(dtype=dtype, device=problem.device)
    contact_index = contact_index.to(problem.device)
    terms, energy, grad = evaluate(problem, x, contact_index, timings)
    return SynthesisState(x, contact_index, terms, energy, grad, torch.zeros(x.shape[1], dtype=dtype,
                                                                              device=problem.device))


def nearest_contacts(problem: SynthesisProblem, rotation: torch.Tensor, translation: torch.Tensor,
                     joints: torch.Tensor) -> torch.Tensor:
    """(B, M) indices of the M contact candidates nearest to the object surface per grasp."""
    require(problem.config.num_contacts <= problem.hand.contact_link_index.shape[0],
            f"num_contacts ({problem.config.num_contacts}) exceeds the hand's contact candidates")
    with torch.no_grad():
        candidates, _ = problem.hand.pose(rotation, translation, joints).contact_candidates()
        closest, _ = problem.obj.closest_points(candidates)
        distance = (candidates - closest.to(candidates)).norm(dim=-1)
    return distance.topk(problem.config.num_contacts, dim=1, largest=False).indices


def anneal_step(problem: SynthesisProblem, state: SynthesisState, step: int, generator: torch.Generator,
                timings: dict[str, float] | None = None) -> torch.Tensor:
    """One RMSProp + annealing step (module steps 1-3), updating ``state`` in place; returns accepted (B,)."""
    cfg = problem.config
    state.ema = cfg.rmsprop_mu * state.grad.square().mean(0) + (1 - cfg.rmsprop_mu) * state.ema
    x_new = state.x - step_size_at(step, cfg) * state.grad / (state.ema.sqrt() + 1e-6)
    num_candidates = problem.hand.contact_link_index.shape[0]
    index_new = resample_contacts(state.contact_index, num_candidates, cfg.switch_probability, generator)
    terms, energy, grad = evaluate(problem, x_new, index_new, timings)
    accept = metropolis_accept(state.energy, energy, temperature_at(step, cfg), generator)
    keep = accept[:, None]
    state.x = torch.where(keep, x_new, state.x)
    state.contact_index = torch.where(keep, index_new, state.contact_index)
    state.grad = torch.where(keep, grad, state.grad)
    state.energy = torch.where(accept, energy, state.energy)
    state.terms = {n: torch.where(accept, terms[n], state.terms[n]) for n in TERM_NAMES}
    return accept


def synthesise(hand: HandModel, obj: ObjectModel, config: SynthesisConfig, *, generator: torch.Generator,
               problem: SynthesisProblem | None = None, profile: bool = False,
               start: Grasp | None = None) -> SynthesisResult:
    """Run annealing steps ``config.first_step .. config.iterations - 1`` on ``config.batch_size``
    grasps of one object (with early rejection at ``config.prune_steps``).

    Args:
        hand, obj: the hand and the object (object frame = the mesh frame); ``obj`` may be a
            :class:`~equigrasp.objects.cloud.CloudObject`.
        generator: the only source of randomness (object points, initial poses, contacts, acceptance).
        problem: a prebuilt :class:`SynthesisProblem` for this hand, object and config (else built here).
        profile: also return per-stage wall seconds (fk, contacts, each term, backward) in ``timings``.
            Results are on the CPU; the run is on ``problem.device`` (build the problem with
            ``device=`` to use a GPU; the random draws stay on the generator's CPU, so a device
            run draws the same numbers as a CPU run).
        start: ``config.batch_size`` grasps of ``hand`` (object frame) to start from instead of
            the random initialisation.
    """
    require_generator(generator, "synthesise")
    if start is not None:
        require(isinstance(start, Grasp) and start.hand == hand.name and len(start) == config.batch_size,
                f"start must be a Grasp of {config.batch_size} {hand.name!r} grasps (config.batch_size), got "
                f"{type(start).__name__}" + (f" of {len(start)} {start.hand!r} grasps" if isinstance(start, Grasp)
                                               else ""))
        require(start.joint_names == tuple(hand.joint_names), f"start's joints are not in {hand.name!r}'s order")
    if problem is None:
        problem = SynthesisProblem.build(hand, obj, config, generator)
    elif problem.hand is not hand or problem.obj is not obj or problem.config != config:
        raise InvalidInputError("problem was built for another hand, object or config; build it with "
                                "SynthesisProblem.build(hand, obj, config, generator)")
    timings: dict[str, float] | None = {} if profile else None
    began = time.perf_counter()
    state = initial_state(problem, generator, timings=timings, start=start)
    log = {n: [state.terms[n].mean()] for n in TERM_NAMES} | {"total": [state.energy.mean()], "accept": []}
    kept = torch.arange(state.energy.shape[0], device=problem.device)
    prune = set(config.prune_steps)
    for step in range(config.first_step, config.iterations):
        if step in prune:
            rows = lowest_energy(state.energy, config.prune_keep)
            state, kept = state.select(rows), kept[rows]
        accept = anneal_step(problem, state, step, generator, timings)
        for n in TERM_NAMES:
            log[n].append(state.terms[n].mean())
        log["total"].append(state.energy.mean())
        log["accept"].append(accept.float().mean())
    rotation, translation, joints = (v.cpu() for v in decode(state.x, config))
    seconds = time.perf_counter() - began  # a device run: copied back to the CPU
    return SynthesisResult(rotation, translation, joints, state.contact_index.cpu(),
                           {n: t.cpu() for n, t in state.terms.items()}, state.energy.cpu(),
                           {n: torch.stack(v).cpu() for n, v in log.items()}, seconds, timings or {}, kept.cpu())
