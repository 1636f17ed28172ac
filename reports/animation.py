"""The run report's mission animation: the robot drawn from an engine's recorded body poses.

:func:`animation_context` turns a run's body poses (:meth:`harness.results.run_result.RunResult.poses`,
poses.parquet) and run.json's ``geometry`` block (:mod:`harness.results.geometry`) into the data the
page's script (``templates/animation.js``) draws: the part meshes in their own frames
(:mod:`reports.scene`), per stage each part's body and pose in it, and per engine the body poses at
the display frames.  The script places every part from its body's pose, frame by frame.

Display thinning only: frames at :data:`FRAME_RATE_HZ` per simulated second (the sample nearest to
each frame time, and each stage's first and last sample); poses.parquet keeps every sample.  Every
engine is shown at the same frame times (the reference's samples where it has them).

The "difference" option draws a second engine's configuration against the shown engine's: each
body's pose is the shown one moved by ``factor`` times the difference (position ``p + f (p2 - p)``,
orientation ``q * (q^-1 q2)^f``); the factor is stated in the page, by default the power of ten that
makes the largest body position difference about half a module edge.
"""
from __future__ import annotations

import base64
import json
import math

import numpy as np

from reports import scene

FRAME_RATE_HZ = 10.0
DIFF_COLOUR = "#e4572e"
DIV_ID = "anim-plot"
#: magnification factors offered for the difference view (powers of ten)
FACTORS = tuple(10.0 ** k for k in range(0, 13))


def b64(a, dtype) -> str:
    """A numpy array as base64 of its little-endian bytes (decoded by the page's script)."""
    return base64.b64encode(np.ascontiguousarray(np.asarray(a, dtype=np.dtype(dtype).newbyteorder("<"))).tobytes()).decode()


def frame_indices(t: np.ndarray, rate_hz: float = FRAME_RATE_HZ) -> np.ndarray:
    """Indices of the samples ``t`` (sorted) nearest to a grid of ``rate_hz`` frames per second from
    the first to the last sample; the first and last samples are always kept."""
    t = np.asarray(t, dtype=float)
    if len(t) <= 2:
        return np.arange(len(t))
    n = max(1, int(round((t[-1] - t[0]) * rate_hz)))
    targets = np.linspace(t[0], t[-1], n + 1)
    right = np.clip(np.searchsorted(t, targets), 1, len(t) - 1)
    left = right - 1
    nearest = np.where(np.abs(t[left] - targets) <= np.abs(t[right] - targets), left, right)
    return np.unique(np.concatenate([[0, len(t) - 1], nearest]))


def _pose_rows(poses: dict, names: list[str]) -> np.ndarray:
    """(S, N, 7) [px py pz qw qx qy qz] of an engine's stage poses, bodies in ``names`` order."""
    index = {b: k for k, b in enumerate(poses["bodies"])}
    missing = [b for b in names if b not in index]
    if missing:
        raise ValueError(f"poses of stage {poses['stage']}: no body {missing[0]!r}")
    order = [index[b] for b in names]
    return np.concatenate([poses["origin"][:, order], poses["quat"][:, order]], axis=2)


def quat_rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors ``v`` (..., 3) by unit quaternions ``q`` (..., 4) (w, x, y, z)."""
    w, u = q[..., :1], q[..., 1:]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def part_positions(body_poses: np.ndarray, body_of: np.ndarray, part_pos: np.ndarray) -> np.ndarray:
    """World positions (F, P, 3) of the parts' frame origins for body poses (F, N, 7) [p, q]."""
    b = body_poses[:, body_of]  # (F, P, 7)
    return b[..., :3] + quat_rotate(b[..., 3:], np.broadcast_to(part_pos, b[..., :3].shape))


def default_factor(diff_m: float, edge: float) -> float:
    """The power of ten that makes a position difference ``diff_m`` about half a module edge (1 when
    the difference is already that large or there is none)."""
    if not diff_m > 0 or not math.isfinite(diff_m):
        return 1.0
    k = math.floor(math.log10(0.5 * edge / diff_m))
    return float(10.0 ** min(max(k, 0), 12))


def animation_context(result) -> dict:
    """``{"available": False, "reason": ...}`` or the animation's page data (``data``: JSON text for
    the script; ``engines``, ``frames``, ``samples``, ``factors`` for the page's controls and notes)."""
    geometry = (result.info or {}).get("geometry")
    if not geometry:
        return dict(available=False, reason="run.json has no part geometry (the mission is not a lattice scenario, "
                                            "or the run was written before the geometry block existed)")
    table = result.poses()
    if table.empty:
        return dict(available=False, reason="the run has no body poses (no poses.parquet)")
    shapes = scene.shapes_from_geometry(geometry)
    parts = sorted(shapes, key=scene.part_order)
    part_index = {p: k for k, p in enumerate(parts)}
    groups = scene.mesh_groups(shapes, parts)
    recorded = set(table["engine"].unique())
    engines = [e for e in result.engines if e in recorded]
    engines = (["reference"] if "reference" in engines else []) + [e for e in engines if e != "reference"]

    stages_out, frames_t, frames_stage, frames_offset = [], [], [], []
    per_engine = {e: [] for e in engines}
    slots = 0
    n_samples = 0
    layouts, modules_seen = [], []
    module_parts = np.array([k for k, p in enumerate(parts) if p != "platform"], dtype=int)
    for s_index, st in enumerate(geometry["stages"]):
        number = int(st["stage"])
        names = [b["name"] for b in st["bodies"]]
        body_of = np.full(len(parts), -1, dtype=np.int32)
        quat = np.tile([1.0, 0.0, 0.0, 0.0], (len(parts), 1))
        pos = np.zeros((len(parts), 3))
        for b, body in enumerate(st["bodies"]):
            for part in body["parts"]:
                k = part_index[part["part"]]
                body_of[k], quat[k], pos[k] = b, part["quat"], part["p"]
        layouts.append((body_of, pos))
        stages_out.append(dict(stage=number, bodies=len(names), bodyOfPart=body_of.tolist(), partQuat=b64(quat, "f4"),
                               partPos=b64(pos, "f4")))
        rows = {}
        for e in engines:
            try:
                rows[e] = result.body_poses(e, number)
            except KeyError:
                continue
        if not rows:
            continue
        timeline = rows["reference"] if "reference" in rows else max(rows.values(), key=lambda r: len(r["t"]))
        n_samples += len(timeline["t"])
        t_frames = timeline["t"][frame_indices(timeline["t"])]
        for e in engines:
            out = np.full((len(t_frames), len(names), 7), np.nan)
            if e in rows:
                r = rows[e]
                values = _pose_rows(r, names)
                k = np.clip(np.searchsorted(r["t"], t_frames), 0, len(r["t"]) - 1)
                k_left = np.clip(k - 1, 0, len(r["t"]) - 1)
                k = np.where(np.abs(r["t"][k_left] - t_frames) < np.abs(r["t"][k] - t_frames), k_left, k)
                ok = np.abs(r["t"][k] - t_frames) <= 0.5 / FRAME_RATE_HZ
                out[ok] = values[k[ok]]
            per_engine[e].append(out.reshape(-1, 7))
        first = per_engine[engines[0]][-1].reshape(len(t_frames), len(names), 7)
        first = first[np.isfinite(first).all(axis=(1, 2))]
        if len(first):
            modules_seen.append(part_positions(first, body_of[module_parts], pos[module_parts]).reshape(-1, 3))
        frames_t.append(t_frames)
        frames_stage += [s_index] * len(t_frames)
        frames_offset += list(slots + len(names) * np.arange(len(t_frames)))
        slots += len(names) * len(t_frames)
    if not frames_t:
        return dict(available=False, reason="no engine recorded poses of the mission's stages")
    engine_poses = {e: np.concatenate(v) if v else np.full((slots, 7), np.nan) for e, v in per_engine.items()}
    edge = min((g.get("edge_m", math.inf) for g in geometry["parts"].values()), default=0.15)
    edge = edge if math.isfinite(edge) else 0.15
    ref = engine_poses[engines[0]]
    factors = {engines[0]: "1"}
    for e in engines[1:]:
        d = np.linalg.norm(engine_poses[e][:, :3] - ref[:, :3], axis=1)
        factors[e] = f"{default_factor(float(np.nanmax(d)) if np.isfinite(d).any() else 0.0, edge):g}"  # as the menu's values
    platform = geometry["parts"].get("platform", {}).get("size_m", [1.0, 1.0, 1.0])
    events = _events(result)
    data = dict(
        divId=DIV_ID, parts=parts, engines=engines, factors=factors,
        groups=[dict(name=g, colour=scene.GROUP_COLOURS[g], parts=[part_index[p] for p in groups[g].parts],
                     counts=[len(v) for v in groups[g].local],
                     local=b64(np.concatenate(groups[g].local) if groups[g].parts else np.zeros((0, 3)), "f4"),
                     faces=b64(groups[g].faces, "u2" if groups[g].n_vertices < 65536 else "i4"),
                     faceType="u2" if groups[g].n_vertices < 65536 else "i4") for g in scene.GROUPS],
        stages=stages_out,
        frames=dict(t=b64(np.concatenate(frames_t), "f8"), stage=frames_stage, offset=[int(o) for o in frames_offset]),
        poses={e: b64(v, "f4") for e, v in engine_poses.items()},
        triad=dict(origin=[0.0, 0.0, float(platform[2]) / 2 + 1.2 * edge], length=2.0 * edge),
        modules=[(part_index[p], p.split(".")[0][1:]) for p in parts if p.endswith(".active")],
        edge=edge, stageStarts=[float(t) for t in (result.info.get("scenario") or {}).get("stage_starts_s", [])],
        events=events)
    box = None
    if modules_seen:
        box = scene.view_box(np.vstack(modules_seen), 1.5 * edge)
    n_frames = len(frames_stage)
    return dict(available=True, data=json.dumps(data, separators=(",", ":")).replace("</", "<\\/"), engines=engines,
                frames=n_frames, samples=n_samples, rate=FRAME_RATE_HZ, factors=FACTORS,
                default_engine=engines[0], figure=_figure(groups, box), div_id=DIV_ID)


def _events(result) -> list[dict]:
    for info in (result.info.get("engines") or {}).values():
        evs = info.get("events") or []
        if evs:
            return [dict(t=float(e["t"]), text="; ".join(e.get("events", [])).replace("<->", "\u2194")) for e in evs]
    return []


def _figure(groups, box) -> dict:
    """The empty scene the script fills: the shown engine's three meshes, the difference engine's
    three (hidden until chosen), the platform triad's three axes and the module numbers."""
    data = []  # meshes without vertices or faces: the script sets both on its first draw
    for g in scene.GROUPS:
        data.append(groups[g].trace(np.zeros((0, 3)), name=g) | dict(i=[], j=[], k=[]))
    for g in scene.GROUPS:
        tr = groups[g].trace(np.zeros((0, 3)), name=f"difference {g}", colour=DIFF_COLOUR, opacity=0.45)
        data.append(tr | dict(i=[], j=[], k=[], visible=False))
    for axis, colour in zip("xyz", ("#d62728", "#2ca02c", "#1f77b4")):
        data.append(scene.lines_trace([], f"platform {axis} axis", colour, width=7))
    data.append(scene.text_trace(np.zeros((0, 3)), [], "module numbers", size=15))
    layout = scene.scene_layout(640, "", box)
    layout["margin"] = dict(l=0, r=0, t=10, b=0)
    return dict(data=data, layout=layout)
