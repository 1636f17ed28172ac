"""``msr-harness view SCENARIO``: the assembly in 3D at the start and end of every stage, from the
compiled mission plan alone (no engine runs).

For each stage (:func:`stage_configurations`): its start (the stage's tree at the motion's start
value: after the stage's events, on the lattice), the closest approach of two module centres found by
the feasibility sweep (:attr:`harness.mission.feasibility.LatticeStage.closest_pair`, drawn as a line
with its distance), and its end (the motion evaluated at the stage end).  Body poses come from
forward kinematics (:func:`harness.model.kinematics.body_poses`) with the platform at its place in
the world (platform) frame; parts are placed with their pose in their body.  The faces that dock
(orange) or undock (red) at a stage's events are highlighted at its start (the modules drawn
translucent there and at the closest approach, since those faces and lines lie between modules),
platform ports outlined
(arm port, cabin), joint axes drawn through the module centres, modules numbered.

:func:`render_view` returns one self-contained page (plotly.js embedded by :mod:`reports.plotlyjs`):
a Plotly scene with mouse orbit and zoom, camera presets, and a slider with one step per
configuration (the URL fragment ``#stage-2-end`` opens a step directly, ``#stage-2-end/top`` also
sets the camera: one of :data:`reports.scene.CAMERAS`).
"""
from __future__ import annotations

import html
import json
import math
from dataclasses import dataclass, field

import numpy as np

from harness.model.kinematics import body_poses, world_axes
from harness.results.geometry import plan_geometry
from harness.model.topology import PLATFORM, half_name, part_world_poses
from reports import scene
from reports.plotlyjs import PLOT_CONFIG, figure_div, plotly_script

MOMENTS = ("start", "closest", "end")
#: opacity of the module halves where docking faces or the closest approach are drawn (they lie between modules)
EVENT_OPACITY = 0.35
FIGURE_ID = "view"


@dataclass
class Configuration:
    """One drawn configuration of the assembly."""

    name: str  # the slider step / frame name and URL fragment: 'stage-2-end'
    label: str
    stage: object  # harness.mission.plan.StagePlan
    moment: str  # one of MOMENTS
    t: float | None  # mission time (s); None for the closest approach (a sweep fraction, not a time)
    q: np.ndarray  # joint positions in the stage tree's order (rad)
    R: np.ndarray  # (N, 3, 3) body orientations
    origin: np.ndarray  # (N, 3) body frame origins (m)
    part_poses: dict  # part -> (R, p) in the world
    docked: list = field(default_factory=list)  # (part, face) of the stage's dock events (start only)
    undocked: list = field(default_factory=list)
    closest: tuple | None = None  # (module a, module b, distance m) at the closest approach


def base_pose(tree, platform_centre) -> tuple[np.ndarray, np.ndarray]:
    """World pose of a tree's base body frame with the platform at ``platform_centre`` in its own
    orientation (the world frame is the platform frame at t = 0)."""
    part = next(p for p in tree.bodies[0].parts if p.name == PLATFORM)
    R_base = np.asarray(part.R, dtype=float).T
    return R_base, np.asarray(platform_centre, dtype=float) - R_base @ np.asarray(part.p, dtype=float)


def configuration(plan, stage, moment: str, q: np.ndarray, t: float | None) -> Configuration:
    sc = plan.source
    R0, p0 = base_pose(stage.tree, sc.platform.centre)
    R, origin = body_poses(stage.tree, R0, p0, q)
    label = f"stage {stage.number} {moment}" + (f" (t = {t:g} s)" if t is not None else "")
    cfg = Configuration(f"stage-{stage.number}-{moment}", label, stage, moment, t, np.asarray(q, dtype=float), R, origin,
                        part_world_poses(stage.tree, R, origin))
    if moment == "start":
        for ev in stage.events:
            if ev.action in ("dock", "undock"):
                (cfg.docked if ev.action == "dock" else cfg.undocked).extend((p.part, p.face) for p in (ev.a, ev.b))
    return cfg


def stage_configurations(plan, stages=None) -> list[Configuration]:
    """Start, closest approach (stages with motion) and end of each stage (numbers from 1; default all)."""
    out = []
    for stage in plan.stages:
        if stages is not None and stage.number not in stages:
            continue
        q0 = stage.motion.evaluate(stage.start)[0]
        q1 = stage.motion.evaluate(stage.end)[0]
        out.append(configuration(plan, stage, "start", q0, stage.start))
        lat = stage.lattice
        if lat is not None and lat.closest_pair:
            t_close = stage.start + lat.closest_time
            cfg = configuration(plan, stage, "closest", stage.motion.evaluate(t_close)[0], t_close)
            a, b = lat.closest_pair
            cfg.closest = (a, b, lat.min_distance_cells * plan.source.edge)
            cfg.label = f"stage {stage.number} closest approach (t = {t_close:g} s)"
            out.append(cfg)
        out.append(configuration(plan, stage, "end", q1, stage.end))
    return out


def module_centres(sc, cfg: Configuration) -> np.ndarray:
    return np.array([cfg.part_poses[half_name(m, "active")][1] for m in sc.module_ids])


class ViewScene:
    """The traces of every configuration of one mission, in a fixed order (a frame per configuration)."""

    def __init__(self, plan):
        self.plan = plan
        self.sc = plan.source
        self.geometry = plan_geometry(plan)
        self.shapes = scene.shapes_from_geometry(self.geometry)
        self.groups = scene.mesh_groups(self.shapes)

    def traces(self, cfg: Configuration) -> list[dict]:
        sc, edge = self.sc, self.sc.edge
        # docking faces lie between modules, and so does the closest approach's line between two
        # neighbours: there the modules turn translucent to show them
        opacity = EVENT_OPACITY if (cfg.docked or cfg.undocked or cfg.closest) else 1.0
        out = [self.groups[g].trace(self.groups[g].world(cfg.part_poses), name=g, opacity=1.0 if g == "platform" else opacity)
               for g in scene.GROUPS]
        for kind, faces, colour in (("docking faces", cfg.docked, scene.DOCK_COLOUR),
                                    ("undocking faces", cfg.undocked, scene.UNDOCK_COLOUR)):
            patches = [scene.face_patch(self.shapes[part], cfg.part_poses[part], face) for part, face in faces
                       if part != PLATFORM]
            out.append(scene.patches_trace(patches, kind, colour))
        axes, anchors = world_axes(cfg.stage.tree, cfg.R, cfg.origin)
        out.append(scene.lines_trace([(a - 0.8 * edge * u, a + 0.8 * edge * u) for u, a in zip(axes, anchors)],
                                     "joint axes", scene.AXIS_COLOUR, width=5))
        centres = module_centres(sc, cfg)
        out.append(scene.text_trace(scene.label_points(centres, sc.platform.centre, edge), [str(m) for m in sc.module_ids],
                                    "module numbers"))
        ports = {name: (g["face"], np.asarray(g["centre_m"], dtype=float)) for name, g in self.geometry["ports"].items()}
        highlighted = {f for part, f in cfg.docked + cfg.undocked if part == PLATFORM}
        normal = [s for name, (face, c) in ports.items() if name not in highlighted for s in scene.port_square(c, face, edge)]
        out.append(scene.lines_trace(normal, "platform ports", scene.PORT_COLOUR, width=6))
        for faces, colour, kind in ((cfg.docked, scene.DOCK_COLOUR, "docking port"),
                                    (cfg.undocked, scene.UNDOCK_COLOUR, "undocking port")):
            names = [f for part, f in faces if part == PLATFORM]
            out.append(scene.lines_trace([s for n in names for s in scene.port_square(ports[n][1], ports[n][0], edge)],
                                         kind, colour, width=9))
        out.append(scene.text_trace([c + scene.face_normal(face) * 1.5 * edge for face, c in ports.values()],
                                    [f"{name} port" for name in ports], "port names", scene.PORT_COLOUR, size=13))
        if cfg.closest is not None:
            a, b, d = cfg.closest
            ca, cb = (cfg.part_poses[half_name(m, "active")][1] for m in (a, b))
            out.append(scene.lines_trace([(ca, cb)], "closest approach", scene.CLOSEST_COLOUR, width=8))
            out.append(scene.text_trace([(ca + cb) / 2 + np.array([0.0, 0.0, 0.6 * edge])],
                                        [f"m{a}\u2013m{b}: {d:.4f} m"], "closest approach distance",
                                        scene.CLOSEST_COLOUR, size=15))
        else:
            out.append(scene.lines_trace([], "closest approach", scene.CLOSEST_COLOUR, width=8))
            out.append(scene.text_trace(np.zeros((0, 3)), [], "closest approach distance", scene.CLOSEST_COLOUR))
        return out

    def box(self, configs: list[Configuration]):
        """The shown region: the module centres of every configuration and the ports' cells, 1.5
        edges around (the platform is clipped to a slab under the modules)."""
        edge = self.sc.edge
        points = [module_centres(self.sc, c) for c in configs]
        points += [np.asarray(cell, float) * edge for _, cell in self.sc.platform.ports.values()]
        lo, hi = scene.view_box(np.vstack(points), 1.5 * edge)
        return lo, hi

    def figure(self, configs: list[Configuration]) -> dict:
        frames = []
        for cfg in configs:
            data = self.traces(cfg)
            for tr in data[:len(scene.GROUPS)]:  # faces never change: a frame moves the vertices (and sets the opacity)
                for key in ("i", "j", "k", "color", "lighting", "lightposition", "flatshading", "hoverinfo", "showlegend"):
                    tr.pop(key, None)
            frames.append(dict(name=cfg.name, data=data, traces=list(range(len(data))),
                               layout=dict(title=dict(text=f"{html.escape(self.plan.name)}: {cfg.label}"))))
        first = self.traces(configs[0])
        steps = [dict(method="animate", label=_step_label(cfg),
                      args=[[cfg.name], dict(mode="immediate", frame=dict(duration=0, redraw=True),
                                             transition=dict(duration=0))]) for cfg in configs]
        layout = scene.scene_layout(760, f"{html.escape(self.plan.name)}: {configs[0].label}", self.box(configs))
        layout["sliders"] = [dict(active=0, steps=steps, x=0.02, len=0.96, y=0.0, yanchor="top", pad=dict(t=10, b=10),
                                  currentvalue=dict(prefix="", visible=True, xanchor="left"))]
        layout["margin"] = dict(l=0, r=0, t=40, b=90)
        return dict(data=first, layout=layout, frames=frames)


def _step_label(cfg: Configuration) -> str:
    return f"{cfg.stage.number} {cfg.moment}"


#: the URL fragment's camera, set in the layout before the figure is drawn
_FRAGMENT_CAMERA = """
var cameras = %s, wanted = decodeURIComponent(location.hash.slice(1)).split("/")[1];
if (wanted && cameras[wanted]) layout.scene.camera = cameras[wanted];
"""

#: the URL fragment's configuration, shown once the figure is drawn
_FRAGMENT_FRAME = """
var names = %s, k = names.indexOf(decodeURIComponent(location.hash.slice(1)).split("/")[0]);
if (k > 0) {
  return Plotly.animate(div, [names[k]], {mode: "immediate", frame: {duration: 0, redraw: true}, transition: {duration: 0}})
    .then(function () { return Plotly.relayout(div, {"sliders[0].active": k}); });
}
"""

STYLE = """
body { font-family: system-ui, sans-serif; margin: 1em auto; max-width: 1400px; color: #222; padding: 0 1em; }
h1 { font-size: 1.4em; margin-bottom: 0.2em; } .meta { color: #555; font-size: 0.9em; margin-top: 0; }
table { border-collapse: collapse; font-size: 0.85em; margin: 0.8em 0; }
th, td { border: 1px solid #ccc; padding: 3px 7px; text-align: left; vertical-align: top; }
th { background: #f3f3f3; } .swatch { display: inline-block; width: 0.9em; height: 0.9em; border: 1px solid #777;
vertical-align: -0.1em; margin: 0 0.25em 0 0.9em; }
"""


def _stage_rows(plan, configs) -> str:
    shown = {c.stage.number for c in configs}
    rows = []
    for stage in plan.stages:
        if stage.number not in shown:
            continue
        moving = ", ".join(f"{j} {math.degrees(d):+g} deg" for j, d in stage.moving.items()) or "none"
        events = "<br>".join(html.escape(str(e)) for e in stage.events) or "none"
        lat = stage.lattice
        closest = "—"
        if lat is not None and lat.closest_pair:
            a, b = lat.closest_pair
            closest = (f"m{a}\u2013m{b}: {lat.min_distance_cells * plan.source.edge:.4f} m "
                       f"({lat.min_distance_cells:.3f} cells) at t = {stage.start + lat.closest_time:g} s")
        rows.append(f"<tr><th>{stage.number}</th><td>{html.escape(stage.name)}</td><td>{stage.start:g}–{stage.end:g} s</td>"
                    f"<td>{events}</td><td>{html.escape(moving)}</td><td>{closest}</td></tr>")
    return ("<table id='stages'><tr><th>stage</th><th>name</th><th>time</th><th>events (at the start)</th>"
            "<th>motion</th><th>closest approach of two module centres (feasibility sweep)</th></tr>"
            + "".join(rows) + "</table>")


def render_view(plan, stages=None) -> str:
    """The view page of a compiled lattice mission (``stages``: stage numbers to show, default all)."""
    from harness.mission.scenario import Scenario

    if not isinstance(plan.source, Scenario):
        raise ValueError(f"{plan.name}: the view needs a lattice scenario (part geometry and ports)")
    configs = stage_configurations(plan, stages)
    vs = ViewScene(plan)
    fig = vs.figure(configs)
    names = [c.name for c in configs]
    div = figure_div(fig, FIGURE_ID, PLOT_CONFIG, height=760, before=_FRAGMENT_CAMERA % json.dumps(scene.CAMERAS),
                     after=_FRAGMENT_FRAME % json.dumps(names))
    legend = "".join(f"<span class='swatch' style='background:{c}'></span>{html.escape(t)}" for c, t in (
        (scene.ACTIVE_COLOUR, "active half"), (scene.PASSIVE_COLOUR, "passive half"), (scene.PLATFORM_COLOUR, "platform"),
        (scene.DOCK_COLOUR, "face docking at the stage start"), (scene.UNDOCK_COLOUR, "face undocking at the stage start"),
        (scene.PORT_COLOUR, "platform port"), (scene.CLOSEST_COLOUR, "closest approach"), (scene.AXIS_COLOUR, "joint axis")))
    sc = plan.source
    return (
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
        f"<title>{html.escape(plan.name)} — msr-harness view</title><style>{STYLE}</style>{plotly_script()}</head><body>\n"
        f"<h1>{html.escape(plan.name)} <span class='meta'>assembly view</span></h1>\n"
        f"<p class='meta'>scenario <code>{html.escape(str(plan.path))}</code> · {len(sc.modules)} modules, edge "
        f"{sc.edge:g} m · world frame: the platform frame at t = 0 · ideal lattice kinematics of the plan (no engine run). "
        "Drag to orbit, scroll to zoom; the slider picks a stage's start, closest approach or end.</p>\n"
        f"<p class='meta'>{legend}</p>\n{div}\n{_stage_rows(plan, configs)}\n</body></html>\n")
