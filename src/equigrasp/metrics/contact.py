"""Per-grasp geometric figures at the grasp pose: penetration depth and contact statistics.

- **penetration depth** (DexGraspAnything / UniDexGrasp): for each hand surface point take the
  nearest object surface point; the point is inside if it lies on the inner side of the
  object's surface there, and its depth is that distance. A grasp's depth is the maximum over
  its surface points (0 when none is inside). Computed with the object's exact mesh SDF
  (:func:`equigrasp.physics.penetration.penetration_depth_sdf`), the same test without the
  sample spacing of a point cloud.
- **contacts**: a contact candidate (pad point of :meth:`HandModel.contact_candidates`) is in
  contact when its unsigned distance to the object surface is at most ``threshold`` (5 mm by
  default, DexGraspBench's contact margin). Candidates are grouped by finger (the fingertip
  whose chain from the root contains the candidate's link) and ``palm`` (every other link).
"""

from __future__ import annotations

import torch

from equigrasp.grasp import Grasp
from equigrasp.physics.contact import contact_distance
from equigrasp.physics.penetration import penetration_depth_sdf

CONTACT_THRESHOLD_M = 0.005
PALM = "palm"


def _chunks(grasp: Grasp, size: int):
    for start in range(0, len(grasp), size):
        yield grasp[start:start + size]


@torch.no_grad()
def penetration_depth(hand, obj, grasp: Grasp, *, chunk: int = 64) -> torch.Tensor:
    """(B,) deepest hand surface point inside the object (m, >= 0) per grasp, object frame."""
    depths = []
    for part in _chunks(grasp, chunk):
        points = hand.surface_points(part.rotation, part.translation, part.joints)  # (b, P, 3)
        depths.append(penetration_depth_sdf(obj, points.double()))
    return torch.cat(depths) if depths else torch.zeros(0, dtype=torch.float64)


def finger_groups(hand) -> tuple[tuple[str, ...], torch.Tensor]:
    """Group names (fingertip names, then ``palm``) and (C,) group index of each contact candidate."""
    tip_links = [hand.link_index(f.link) for f in hand.spec.fingertips]
    chains = []
    for tip in tip_links:  # links on the path from the fingertip link up to the root
        chain, link = set(), tip
        while link >= 0:
            chain.add(link)
            link = hand.link_parents[link]
        chains.append(chain)
    shared = set.intersection(*chains) if chains else set()
    names = tuple(hand.fingertip_names) + (PALM,)
    group = []
    for link in hand.contact_link_index.tolist():
        owners = [i for i, chain in enumerate(chains) if link in chain and link not in shared]
        group.append(owners[0] if len(owners) == 1 else len(names) - 1)
    return names, torch.tensor(group, dtype=torch.long)


@torch.no_grad()
def contact_counts(hand, obj, grasp: Grasp, *, threshold: float = CONTACT_THRESHOLD_M,
                   chunk: int = 64) -> tuple[tuple[str, ...], torch.Tensor]:
    """Group names and (B, G) number of contact candidates within ``threshold`` of the surface."""
    names, group = finger_groups(hand)
    counts = []
    for part in _chunks(grasp, chunk):
        points, _ = hand.contact_candidates(part.rotation, part.translation, part.joints)
        near = contact_distance(obj, points.double()).abs() <= threshold  # (b, C)
        per_group = torch.zeros(len(part), len(names), dtype=torch.long)
        per_group.index_add_(1, group, near.long())
        counts.append(per_group)
    total = torch.cat(counts) if counts else torch.zeros(0, len(names), dtype=torch.long)
    return names, total


def contact_summary(names: tuple[str, ...], counts: torch.Tensor) -> dict:
    """Means over grasps: ``contacts_per_grasp``, ``fingers_in_contact`` (groups other than the
    palm with at least one contact), ``palm_in_contact_rate``, ``per_finger`` (name -> mean
    count). NaN means for 0 grasps."""
    c = counts.double()
    if len(c) == 0:
        nan = float("nan")
        return {"contacts_per_grasp": nan, "fingers_in_contact": nan,
                "palm_in_contact_rate": nan, "per_finger": {n: nan for n in names}}
    return {
        "contacts_per_grasp": float(c.sum(dim=1).mean()),
        "fingers_in_contact": float((c[:, :-1] > 0).double().sum(dim=1).mean()),
        "palm_in_contact_rate": float((c[:, -1] > 0).double().mean()),
        "per_finger": {n: float(c[:, i].mean()) for i, n in enumerate(names)},
    }


@torch.no_grad()
def group_contacts(hand, obj, grasp: Grasp, *, threshold: float = CONTACT_THRESHOLD_M
                   ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """One contact per finger / palm group, for analytic quality metrics (Q1).

    Per group, the candidate nearest the object surface; it counts if within ``threshold`` and
    is placed at its closest surface point, with the object's INWARD normal there.

    Returns:
        points (B, G, 3), inward normals (B, G, 3) (object frame), valid (B, G) bool.
    """
    names, group = finger_groups(hand)
    points, normals, valid = [], [], []
    for part in _chunks(grasp, 64):
        candidates, _ = hand.contact_candidates(part.rotation, part.translation, part.joints)
        candidates = candidates.double()
        distance = contact_distance(obj, candidates).abs()  # (b, C)
        best = torch.full((len(part), len(names)), -1, dtype=torch.long)
        best_distance = torch.full((len(part), len(names)), float("inf"), dtype=torch.float64)
        for g in range(len(names)):
            members = (group == g).nonzero()[:, 0]
            if len(members) == 0:
                continue
            d, i = distance[:, members].min(dim=1)
            best[:, g], best_distance[:, g] = members[i], d
        chosen = torch.gather(candidates, 1, best.clamp_min(0)[..., None].expand(-1, -1, 3))
        surface, outward = obj.closest_points(chosen)
        points.append(surface)
        normals.append(-outward)
        valid.append((best >= 0) & (best_distance <= threshold))
    if not points:
        empty = torch.zeros(0, len(names), 3, dtype=torch.float64)
        return empty, empty.clone(), torch.zeros(0, len(names), dtype=torch.bool)
    return torch.cat(points), torch.cat(normals), torch.cat(valid)
