"""``msr-harness view`` (reports/view.py, reports/scene.py): the assembly at the start, closest
approach and end of every stage, from the compiled plan.

The page's mesh vertices are compared with the part meshes of harness/model/mesh.py placed by forward
kinematics of the plan's stage trees; module positions at the stage ends with the lattice model of
the feasibility check; the closest approach with the feasibility sweep.  The browser test renders the
page in headless Chromium (skipped when /usr/bin/chromium is absent).
"""
from __future__ import annotations

import base64
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import PAPER
from harness.mission.plan import compile_mission
from harness.model.kinematics import body_poses
from harness.model.mesh import body_meshes, box_mesh, part_shapes
from harness.model.topology import half_name
from reports import scene
from reports.plotlyjs import figure_json
from reports.view import ViewScene, render_view, stage_configurations

CHROMIUM = Path("/usr/bin/chromium")


@pytest.fixture(scope="module")
def plan():
    return compile_mission(PAPER)


@pytest.fixture(scope="module")
def page(plan) -> str:
    return render_view(plan)


@pytest.fixture(scope="module")
def figure(plan) -> dict:
    return ViewScene(plan).figure(stage_configurations(plan))


def decoded(spec) -> np.ndarray:
    if not isinstance(spec, dict):  # an empty array is written as a plain list
        return np.asarray(spec, dtype=float)
    return np.frombuffer(base64.b64decode(spec["bdata"]), dtype=spec["dtype"])


def xyz(trace) -> np.ndarray:
    return np.column_stack([decoded(trace[a]) for a in "xyz"]).astype(float)


def expected_vertices(plan, stage, q) -> dict[str, np.ndarray]:
    """Per part, the world vertices of its mesh (in its body frame, harness/model/mesh.py) placed by
    the stage tree's forward kinematics, the platform at its place with its own orientation."""
    sc = plan.source
    tree = stage.tree
    base = next(p for p in tree.bodies[0].parts if p.name == "platform")
    R0 = base.R.T
    p0 = np.asarray(sc.platform.centre) - R0 @ base.p
    R, p = body_poses(tree, R0, p0, q)
    out = {}
    for k, placed in enumerate(body_meshes(tree, part_shapes(sc.modules, sc.platform.size), scene.DISPLAY_SEGMENTS)):
        for name, mesh in placed:
            out[name] = mesh.vertices @ R[k].T + p[k]
    return out


def test_page_figure_is_the_figure_data(page, figure):
    data, layout, frames = figure_json(figure)
    assert frames is not None and frames in page and data in page  # the page holds exactly this figure data
    assert [f["name"] for f in figure["frames"]] == [f"stage-{k}-{m}" for k in (1, 2, 3) for m in ("start", "closest", "end")]


def test_view_vertices_sit_at_the_plans_body_poses(plan, figure):
    sc = plan.source
    frames = {f["name"]: f for f in figure["frames"]}
    order = sorted(part_shapes(sc.modules, sc.platform.size), key=scene.part_order)
    for stage in plan.stages:
        q_start = stage.motion.evaluate(stage.start)[0]
        q_end = stage.motion.evaluate(stage.end)[0]
        for moment, q in (("start", q_start), ("end", q_end)):
            expected = expected_vertices(plan, stage, q)
            data = frames[f"stage-{stage.number}-{moment}"]["data"]
            for g, group in enumerate(scene.GROUPS):
                want = np.concatenate([expected[n] for n in order if scene.group_of(n) == group])
                got = xyz(data[g])
                assert got.shape == want.shape, (stage.number, moment, group)
                if group == "platform":  # the box's eight corners, in another order than trimesh's
                    got, want = (np.array(sorted(map(tuple, np.round(a, 5)))) for a in (got, want))
                assert np.abs(got - want).max() < 2e-6, (stage.number, moment, group)  # float32 in the page
    # the platform is the box of the scenario at its centre, axis-aligned, in every configuration
    box = sorted(map(tuple, np.round(box_mesh(sc.platform.size).vertices + np.asarray(sc.platform.centre), 5)))
    for f in figure["frames"]:
        assert sorted(map(tuple, np.round(xyz(f["data"][0]), 5))) == box, f["name"]
    # the first configuration's faces index its vertices
    for g in range(3):
        tr = figure["data"][g]
        faces = np.column_stack([decoded(tr[a]) for a in "ijk"])
        assert faces.min() == 0 and faces.max() == len(decoded(tr["x"])) - 1


def test_display_meshes_are_the_model_meshes():
    """reports.scene builds the part solids without trimesh; they are harness.model.mesh's."""
    import trimesh

    from harness.model.mesh import half_mesh

    for half in ("active", "passive"):
        V, F = scene.mesh_arrays(scene.Half(0.15, 0.0975, half))
        m = half_mesh(0.15, 0.0975, half, scene.DISPLAY_SEGMENTS)
        assert np.array_equal(V, m.vertices) and np.array_equal(F, m.faces)
    V, F = scene.mesh_arrays(scene.Box((1.2, 1.0, 0.8)))
    box = trimesh.Trimesh(V, F, process=False)
    assert box.is_volume and box.volume == pytest.approx(1.2 * 1.0 * 0.8, rel=1e-12)  # closed, outward faces
    assert sorted(map(tuple, V)) == sorted(map(tuple, box_mesh((1.2, 1.0, 0.8)).vertices))


def test_stage_ends_match_the_lattice_model(plan):
    """Module centres from the plan's kinematics at each stage end are the lattice cells of the
    feasibility check; at the end of stage 2 module 6 sits beside module 1 and module 9's passive
    -y face is against the cabin port's module 10."""
    sc = plan.source
    e = sc.edge
    configs = {c.name: c for c in stage_configurations(plan)}
    for stage in plan.stages:
        c = configs[f"stage-{stage.number}-end"]
        for m, cell in stage.lattice.cells_end.items():
            np.testing.assert_allclose(c.part_poses[half_name(m, "active")][1], np.asarray(cell) * e, atol=1e-12)
    end2 = configs["stage-2-end"]
    centre = {m: end2.part_poses[half_name(m, "active")][1] for m in sc.module_ids}
    np.testing.assert_allclose(centre[6] - centre[1], [e, 0, 0], atol=1e-12)  # beside module 1, along +x
    R9, c9 = end2.part_poses[half_name(9, "passive")]
    face9 = c9 + R9 @ np.array([0.0, -1.0, 0.0]) * e / 2  # module 9's passive -y face centre
    cabin_face, cabin_cell = sc.platform.ports["cabin"]
    np.testing.assert_allclose(face9, (np.asarray(cabin_cell) + [0, -0.5, 0]) * e, atol=1e-12)
    np.testing.assert_allclose(centre[10], np.asarray(cabin_cell) * e, atol=1e-12)


def test_closest_approach_is_the_feasibility_sweeps(plan, figure):
    sc = plan.source
    configs = {c.name: c for c in stage_configurations(plan)}
    frames = {f["name"]: f for f in figure["frames"]}
    for stage in plan.stages:
        lat = stage.lattice
        a, b = lat.closest_pair
        assert a < b and 0 < lat.closest_time < stage.duration
        c = configs[f"stage-{stage.number}-closest"]
        ca, cb = (c.part_poses[half_name(m, "active")][1] for m in (a, b))
        # forward kinematics of the plan at the sweep's instant reproduces its distance
        assert np.linalg.norm(ca - cb) == pytest.approx(lat.min_distance_cells * sc.edge, rel=1e-9)
        # and no other pair is closer there
        centres = np.array([c.part_poses[half_name(m, "active")][1] for m in sc.module_ids])
        d = np.linalg.norm(centres[:, None] - centres[None], axis=-1) + np.eye(len(centres)) * 1e9
        assert d.min() == pytest.approx(np.linalg.norm(ca - cb), rel=1e-9)
        data = frames[c.name]["data"]
        line = next(t for t in data if t["name"] == "closest approach")
        pts = np.array([[line[a_][k] for a_ in "xyz"] for k in (0, 1)], dtype=float)
        np.testing.assert_allclose(pts, [ca, cb], atol=1e-12)
        label = next(t for t in data if t["name"] == "closest approach distance")["text"][0]
        assert label == f"m{a}\u2013m{b}: {lat.min_distance_cells * sc.edge:.4f} m"


def test_docking_faces_are_highlighted_at_the_stage_start(plan, figure):
    sc = plan.source
    e = sc.edge
    frames = {f["name"]: f for f in figure["frames"]}
    configs = {c.name: c for c in stage_configurations(plan)}
    c = configs["stage-2-start"]
    assert c.docked == [("m1.active", "+x"), ("m6.active", "+x")]
    assert c.undocked == [("m5.passive", "-y"), ("m6.active", "+y")]
    data = frames["stage-2-start"]["data"]
    dock = next(t for t in data if t["name"] == "docking faces")
    undock = next(t for t in data if t["name"] == "undocking faces")
    for trace, faces in ((dock, c.docked), (undock, c.undocked)):
        V = xyz(trace)
        assert len(V) > 0
        # every highlighted vertex lies on one of the faces' planes, just outside the part
        dist = []
        for part, face in faces:
            R, centre = c.part_poses[part]
            n = R @ scene.face_normal(face)
            dist.append(np.abs((V - centre) @ n - (e / 2 + scene.FACE_LIFT)))
        assert np.min(dist, axis=0).max() < 2e-6
    # docked faces are face to face: their centres coincide (modules 1 and 6 beside each other)
    (R1, c1), (R6, c6) = c.part_poses["m1.active"], c.part_poses["m6.active"]
    np.testing.assert_allclose(c1 + R1 @ [e / 2, 0, 0], c6 + R6 @ [e / 2, 0, 0], atol=1e-12)
    # stage 1 has no events: nothing highlighted; stage 3 docks module 9 to module 10 and undocks the cabin port
    assert not len(decoded(next(t for t in frames["stage-1-start"]["data"] if t["name"] == "docking faces")["x"]))
    s3 = frames["stage-3-start"]["data"]
    assert len(decoded(next(t for t in s3 if t["name"] == "docking faces")["x"])) > 0
    port = next(t for t in s3 if t["name"] == "undocking port")
    assert len([v for v in port["x"] if v is not None]) == 8  # the cabin port's outline: four segments
    assert not next(t for t in frames["stage-2-start"]["data"] if t["name"] == "undocking port")["x"]


def test_view_page_is_self_contained(page):
    from test_report import assert_no_network_resources

    assert_no_network_resources(page)
    assert page.count('id="msr-plotlyjs"') == 1 and 'id="view"' in page


def test_single_stage_view(plan):
    cfgs = stage_configurations(plan, [2])
    assert [c.name for c in cfgs] == ["stage-2-start", "stage-2-closest", "stage-2-end"]
    assert "stage-1-start" not in render_view(plan, [2])


def run_cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "harness", *args], capture_output=True, text=True, cwd=cwd, timeout=300)


def test_view_command(tmp_path):
    out = tmp_path / "view.html"
    r = run_cli("view", str(PAPER), "-o", str(out))
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith(f"wrote {out} (") and "every stage of paper_mission" in r.stdout
    page = out.read_text()
    assert page.startswith("<!DOCTYPE html>") and "stage-3-end" in page
    r = run_cli("view", str(PAPER), "--stage", "2", cwd=tmp_path)  # default output name in the current directory
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "paper_mission_view.html").is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["paper_mission_view.html", "view.html"]


def test_view_command_bad_input_writes_nothing(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(PAPER.read_text().replace("motion = { m3 = 240,", "motion = { m3 = 200,"))
    out = tmp_path / "v.html"
    for args, message in (([str(bad)], rf"error: {re.escape(str(bad))}: stages\[0\]\.motion\.m3: .*not a multiple of 120"),
                          ([str(PAPER), "--stage", "4"], r"error: .*paper_mission\.toml: --stage: must be between 1 and 3, got 4"),
                          ([str(tmp_path / "missing.toml")], r"error: .*missing\.toml"),
                          ([str(PAPER), "-o", str(tmp_path)], rf"error: {re.escape(str(tmp_path))}: -o: is a directory")):
        r = run_cli("view", *args, "-o", str(out)) if "-o" not in args else run_cli("view", *args)
        assert r.returncode == 2, (args, r.stdout, r.stderr)
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and re.match(message, lines[0]), lines
        assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.toml"]


# ------------------------------------------------------------------------------------------- browser


def chromium_shot(url: str, png: Path, profile: Path, size=(1400, 1000), timeout: float = 180):
    """Headless Chromium with WebGL in software (SwiftShader) and no network side traffic: a
    screenshot, the DOM after the page's scripts ran (stdout), console messages on stderr."""
    cmd = [str(CHROMIUM), "--headless", "--no-sandbox", "--disable-gpu", "--use-angle=swiftshader",
           "--enable-unsafe-swiftshader", "--disable-quic", "--no-first-run", "--disable-background-networking",
           "--disable-component-update", "--disable-sync", "--disable-default-apps", "--disable-extensions",
           f"--user-data-dir={profile}", "--enable-logging=stderr", "--v=0", "--virtual-time-budget=20000",
           f"--window-size={size[0]},{size[1]}", f"--screenshot={png}", "--dump-dom", url]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)


#: appended to a page under test: writes every resource the page loaded (Resource Timing: scripts,
#: images, stylesheets, fetch and XHR requests) into the DOM once the page has settled
RESOURCE_PROBE = ("<script>window.addEventListener('load', function () { setTimeout(function () {"
                  "document.body.setAttribute('data-loaded-resources', JSON.stringify("
                  "performance.getEntriesByType('resource').map(function (e) { return e.name; }))); }, 5000); });"
                  "</script>")


def loaded_resources(dom: str) -> list[str]:
    import html as html_module
    import json

    m = re.search(r'data-loaded-resources="([^"]*)"', dom)
    assert m is not None, "the resource probe did not run"
    return json.loads(html_module.unescape(m.group(1)))


#: console lines that are performance notes of the software renderer, not page errors
BENIGN_CONSOLE = ("GL Driver Message", "willReadFrequently")


def console_errors(stderr: str) -> list[str]:
    lines = [ln for ln in stderr.splitlines() if "CONSOLE" in ln or "Uncaught" in ln]
    return [ln for ln in lines if not any(b in ln for b in BENIGN_CONSOLE)]


def scene_pixels(png: Path) -> tuple[int, int, int]:
    """Pixels of the 3D scene's background colour, and inside their bounding box the pixels that are
    neither background nor white, and the green ones (active halves)."""
    from PIL import Image

    with Image.open(png) as im:
        a = np.asarray(im.convert("RGB"), dtype=int)
    bg = np.array([int(scene.BACKGROUND[k:k + 2], 16) for k in (1, 3, 5)])
    is_bg = np.abs(a - bg).sum(axis=2) <= 6
    if not is_bg.any():
        return 0, 0, 0
    rows, cols = np.flatnonzero(is_bg.any(axis=1)), np.flatnonzero(is_bg.any(axis=0))
    box = a[rows[0]:rows[-1] + 1, cols[0]:cols[-1] + 1]
    drawn = ~is_bg[rows[0]:rows[-1] + 1, cols[0]:cols[-1] + 1] & (box.sum(axis=2) < 3 * 250)
    green = (box[..., 1] > box[..., 0] + 40) & (box[..., 1] > box[..., 2] + 40)
    return int(is_bg.sum()), int(drawn.sum()), int(green.sum())


def assert_drawn_scene(png: Path):
    background, drawn, green = scene_pixels(png)
    assert background > 50_000, background  # the WebGL scene is there (its background fills its box)
    assert drawn > 5_000 and green > 500, (drawn, green)  # and holds the robot, green active halves among it


@pytest.mark.skipif(not CHROMIUM.exists(), reason="headless Chromium (/usr/bin/chromium) not installed")
def test_view_renders_in_headless_chromium(page, tmp_path):
    pytest.importorskip("PIL")
    path = tmp_path / "view.html"
    path.write_text(page.replace("</body>", RESOURCE_PROBE + "</body>"))
    png = tmp_path / "view.png"
    proc = chromium_shot(path.resolve().as_uri() + "#stage-2-end", png, tmp_path / "profile")
    assert not console_errors(proc.stderr), console_errors(proc.stderr)
    assert loaded_resources(proc.stdout) == []  # the page loads nothing, from the network or from disk
    assert "stage 2 end (t = 20 s)" in proc.stdout  # the fragment opened the stage 2 end configuration
    assert png.is_file()
    assert_drawn_scene(png)
