"""Built-in object families with size parameters (metres), each a watertight mesh with known ground truth.

Every family varies continuously with its parameters, so a family is a shape space in the sense of the
seed paper (a box of any width, a bottle of any height, ...). All objects stand on the plane z = 0 and
are centred on the world z axis; +x is the front (the spray bottle's nozzle and the mug's handle point
along +x).

Composite objects (spray bottle, mug) are built by boolean union/difference with the manifold3d engine,
so the result is one closed 2-manifold, not a soup of overlapping parts.
"""

from __future__ import annotations

import numpy as np
import trimesh

from graspmoduli._validation import as_positive_float
from graspmoduli.errors import InvalidArgumentError, MeshError

__all__ = ["bottle", "box", "cylinder", "mug", "sphere", "spray_bottle"]

_SECTIONS = 48  # facets around each surface of revolution


def _pos(**kwargs: float) -> dict[str, float]:
    return {k: as_positive_float(v, k) for k, v in kwargs.items()}


def _union(parts: list[trimesh.Trimesh]) -> trimesh.Trimesh:
    mesh = trimesh.boolean.union(parts, engine="manifold")
    return _finish(mesh)


def _finish(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    mesh.merge_vertices()
    mesh.remove_unreferenced_vertices()
    if not mesh.is_watertight or mesh.volume <= 0:
        raise MeshError(f"internal: built-in mesh is not a closed solid (watertight={mesh.is_watertight})")
    return mesh


def box(width: float = 0.07, depth: float = 0.05, height: float = 0.16) -> trimesh.Trimesh:
    """A box standing on the table.

    Args:
        width: extent along x, metres.
        depth: extent along y, metres.
        height: extent along z, metres.
    """
    p = _pos(width=width, depth=depth, height=height)
    m = trimesh.creation.box(extents=(p["width"], p["depth"], p["height"]))
    m.apply_translation((0.0, 0.0, p["height"] / 2))
    # subdivide so that ray casting, sampling and figures see more than 12 triangles
    m = m.subdivide_to_size(max_edge=min(p.values()) / 4)
    return _finish(m)


def cylinder(radius: float = 0.035, height: float = 0.15) -> trimesh.Trimesh:
    """An upright circular cylinder. Args: ``radius``, ``height`` in metres."""
    p = _pos(radius=radius, height=height)
    m = trimesh.creation.cylinder(radius=p["radius"], height=p["height"], sections=_SECTIONS)
    m.apply_translation((0.0, 0.0, p["height"] / 2))
    return _finish(m)


def sphere(radius: float = 0.04) -> trimesh.Trimesh:
    """A sphere resting on the table (centre at z = radius). Args: ``radius`` in metres."""
    p = _pos(radius=radius)
    m = trimesh.creation.icosphere(subdivisions=4, radius=p["radius"])
    m.apply_translation((0.0, 0.0, p["radius"]))
    return _finish(m)


def _revolve(profile_rz: np.ndarray) -> trimesh.Trimesh:
    """Revolve a closed (r, z) profile that starts and ends on the axis (r = 0) about z."""
    return trimesh.creation.revolve(profile_rz, sections=_SECTIONS)


def bottle(
    radius: float = 0.035,
    height: float = 0.22,
    neck_radius: float = 0.013,
    neck_height: float = 0.05,
    shoulder_height: float = 0.04,
) -> trimesh.Trimesh:
    """A surface of revolution: cylindrical body, rounded shoulder, cylindrical neck.

    Args:
        radius: body radius, metres.
        height: total height, metres.
        neck_radius: radius of the neck, metres (< ``radius``).
        neck_height: length of the neck, metres.
        shoulder_height: height of the taper from body to neck, metres.
    """
    p = _pos(radius=radius, height=height, neck_radius=neck_radius, neck_height=neck_height,
             shoulder_height=shoulder_height)
    if p["neck_radius"] >= p["radius"]:
        raise InvalidArgumentError(
            f"bottle neck_radius must be < radius; received neck_radius={neck_radius}, radius={radius}"
        )
    body_h = p["height"] - p["neck_height"] - p["shoulder_height"]
    if body_h <= 0:
        raise InvalidArgumentError(
            f"bottle height must exceed neck_height + shoulder_height = "
            f"{p['neck_height'] + p['shoulder_height']:.4f}; received height={height}"
        )
    r, rn = p["radius"], p["neck_radius"]
    s = np.linspace(0.0, 1.0, 9)[1:-1]
    shoulder = np.column_stack(
        [rn + (r - rn) * np.cos(s * np.pi / 2), body_h + p["shoulder_height"] * np.sin(s * np.pi / 2)]
    )
    profile = np.vstack(
        [[0.0, 0.0], [r, 0.0], [r, body_h], shoulder, [rn, body_h + p["shoulder_height"]],
         [rn, p["height"]], [0.0, p["height"]]]
    )
    return _finish(_revolve(profile))


def spray_bottle(
    body_width: float = 0.08,
    body_depth: float = 0.05,
    body_height: float = 0.15,
    neck_radius: float = 0.014,
    neck_height: float = 0.03,
    head_length: float = 0.075,
    head_height: float = 0.035,
    trigger_length: float = 0.035,
) -> trimesh.Trimesh:
    """A spray bottle like the seed's Fig. 2: flat body, cylindrical neck, trigger head.

    The head sits on the neck and reaches forward (+x) past the body; the trigger hangs under its front.

    Args:
        body_width: body extent along x, metres.
        body_depth: body extent along y, metres.
        body_height: body height, metres.
        neck_radius: neck radius, metres.
        neck_height: neck length, metres.
        head_length: trigger head length along x, metres.
        head_height: trigger head height, metres.
        trigger_length: length of the trigger below the head, metres.
    """
    p = _pos(body_width=body_width, body_depth=body_depth, body_height=body_height, neck_radius=neck_radius,
             neck_height=neck_height, head_length=head_length, head_height=head_height,
             trigger_length=trigger_length)
    if 2 * p["neck_radius"] >= min(p["body_width"], p["body_depth"]):
        raise InvalidArgumentError(
            "spray_bottle neck diameter must be smaller than the body; received "
            f"neck_radius={neck_radius}, body {body_width} x {body_depth}"
        )
    bw, bd, bh = p["body_width"], p["body_depth"], p["body_height"]
    body = trimesh.creation.box(extents=(bw, bd, bh))
    body.apply_translation((0.0, 0.0, bh / 2))
    neck = trimesh.creation.cylinder(radius=p["neck_radius"], height=p["neck_height"] + 0.004, sections=_SECTIONS)
    neck.apply_translation((0.0, 0.0, bh + p["neck_height"] / 2 - 0.002))
    head_w = min(2.2 * p["neck_radius"], bd)
    hl, hh = p["head_length"], p["head_height"]
    head = trimesh.creation.box(extents=(hl, head_w, hh))
    head_z = bh + p["neck_height"] + hh / 2 - 0.002
    head.apply_translation((hl / 2 - 1.2 * p["neck_radius"], 0.0, head_z))
    trig_w = 0.6 * head_w
    trigger = trimesh.creation.box(extents=(0.012, trig_w, p["trigger_length"] + 0.004))
    front_x = hl - 1.2 * p["neck_radius"]
    trigger.apply_translation((front_x - 0.008, 0.0, head_z - hh / 2 - p["trigger_length"] / 2 + 0.002))
    nozzle = trimesh.creation.cylinder(radius=0.25 * hh, height=0.012, sections=24)
    nozzle.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, (0, 1, 0)))
    nozzle.apply_translation((hl - 1.2 * p["neck_radius"] + 0.004, 0.0, head_z + 0.1 * hh))
    return _union([body, neck, head, trigger, nozzle])


def mug(
    radius: float = 0.04,
    height: float = 0.095,
    wall: float = 0.005,
    handle_radius: float = 0.028,
    handle_thickness: float = 0.007,
) -> trimesh.Trimesh:
    """A mug: open cylindrical cup with a toroidal handle on +x (genus 1, not star-shaped).

    Args:
        radius: outer radius of the cup, metres.
        height: cup height, metres.
        wall: wall and base thickness, metres (< ``radius``).
        handle_radius: radius of the handle's centre line, metres.
        handle_thickness: radius of the handle's cross-section, metres.
    """
    p = _pos(radius=radius, height=height, wall=wall, handle_radius=handle_radius,
             handle_thickness=handle_thickness)
    if p["wall"] >= p["radius"] or p["wall"] >= p["height"]:
        raise InvalidArgumentError(
            f"mug wall must be thinner than radius and height; received wall={wall}, radius={radius}, height={height}"
        )
    if 2 * (p["handle_radius"] + p["handle_thickness"]) > p["height"] * 1.2:
        raise InvalidArgumentError(
            "mug handle must fit the cup's height: 2*(handle_radius+handle_thickness) <= 1.2*height; received "
            f"handle_radius={handle_radius}, handle_thickness={handle_thickness}, height={height}"
        )
    r, h, w = p["radius"], p["height"], p["wall"]
    outer = trimesh.creation.cylinder(radius=r, height=h, sections=_SECTIONS)
    outer.apply_translation((0.0, 0.0, h / 2))
    handle = trimesh.creation.torus(major_radius=p["handle_radius"], minor_radius=p["handle_thickness"],
                                    major_sections=48, minor_sections=16)
    handle.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, (1, 0, 0)))  # into the x-z plane
    handle.apply_translation((r + 0.35 * p["handle_radius"], 0.0, h / 2))
    cavity = trimesh.creation.cylinder(radius=r - w, height=h, sections=_SECTIONS)
    cavity.apply_translation((0.0, 0.0, w + h / 2))
    solid = trimesh.boolean.union([outer, handle], engine="manifold")
    return _finish(trimesh.boolean.difference([solid, cavity], engine="manifold"))
