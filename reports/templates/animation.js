// The mission animation of the run report (data: reports/animation.py).  Every part's world pose is
// its body's recorded pose composed with the part's pose in that body; the meshes' vertices (in
// their part frames) are placed by it, frame by frame, and the traces restyled.
(function () {
  var A = JSON.parse(document.getElementById("anim-data").textContent);

  function bytes(text) {
    var s = atob(text), out = new Uint8Array(s.length);
    for (var i = 0; i < s.length; i++) out[i] = s.charCodeAt(i);
    return out.buffer;
  }
  function f32(text) { return new Float32Array(bytes(text)); }
  function f64(text) { return new Float64Array(bytes(text)); }
  function indices(text, type) { return type === "u2" ? new Uint16Array(bytes(text)) : new Int32Array(bytes(text)); }

  var groups = A.groups.map(function (g) {
    var F = indices(g.faces, g.faceType), n = F.length / 3, i = new Int32Array(n), j = new Int32Array(n), k = new Int32Array(n);
    for (var t = 0; t < n; t++) { i[t] = F[3 * t]; j[t] = F[3 * t + 1]; k[t] = F[3 * t + 2]; }
    return {local: f32(g.local), parts: g.parts, counts: g.counts, i: i, j: j, k: k};
  });
  var stages = A.stages.map(function (s) {
    return {bodyOfPart: s.bodyOfPart, quat: f32(s.partQuat), pos: f32(s.partPos), bodies: s.bodies};
  });
  var frameT = f64(A.frames.t), frameStage = A.frames.stage, frameOffset = A.frames.offset;
  var poses = {};
  A.engines.forEach(function (e) { poses[e] = f32(A.poses[e]); });
  var nFrames = frameT.length, nParts = A.parts.length;

  // quaternions (w, x, y, z)
  function qmul(a, b) {
    return [a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
            a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
            a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
            a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0]];
  }
  function qconj(a) { return [a[0], -a[1], -a[2], -a[3]]; }
  function qpow(a, f) {  // a^f for a unit quaternion: the rotation angle times f about the same axis
    var w = Math.max(-1, Math.min(1, a[0])), s = Math.sqrt(a[1] * a[1] + a[2] * a[2] + a[3] * a[3]);
    if (s < 1e-300) return [1, 0, 0, 0];
    var half = Math.atan2(s, w) * f;
    var k = Math.sin(half) / s;
    return [Math.cos(half), a[1] * k, a[2] * k, a[3] * k];
  }
  function qmat(q) {
    var w = q[0], x = q[1], y = q[2], z = q[3];
    return [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
            2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
            2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)];
  }
  function rot(R, v) {
    return [R[0] * v[0] + R[1] * v[1] + R[2] * v[2], R[3] * v[0] + R[4] * v[1] + R[5] * v[2],
            R[6] * v[0] + R[7] * v[1] + R[8] * v[2]];
  }

  function bodyPose(engine, f, b) {
    var a = poses[engine], o = (frameOffset[f] + b) * 7;
    return {p: [a[o], a[o + 1], a[o + 2]], q: [a[o + 3], a[o + 4], a[o + 5], a[o + 6]]};
  }
  // the engine's body poses at frame f, or null where it has none; with a second engine and a
  // factor, that engine's poses magnified about the first's
  function bodyPoses(engine, f, other, factor) {
    var n = stages[frameStage[f]].bodies, out = [];
    for (var b = 0; b < n; b++) {
      var P = bodyPose(engine, f, b);
      if (!isFinite(P.p[0])) return null;
      if (other) {
        var Q = bodyPose(other, f, b);
        if (!isFinite(Q.p[0])) return null;
        P = {p: [P.p[0] + factor * (Q.p[0] - P.p[0]), P.p[1] + factor * (Q.p[1] - P.p[1]), P.p[2] + factor * (Q.p[2] - P.p[2])],
             q: qmul(P.q, qpow(qmul(qconj(P.q), Q.q), factor))};
      }
      out.push(P);
    }
    return out;
  }
  function partPoses(bodies, f) {
    var st = stages[frameStage[f]], out = [];
    for (var k = 0; k < nParts; k++) {
      var B = bodies[st.bodyOfPart[k]];
      var pq = [st.quat[4 * k], st.quat[4 * k + 1], st.quat[4 * k + 2], st.quat[4 * k + 3]];
      var RB = qmat(B.q), d = rot(RB, [st.pos[3 * k], st.pos[3 * k + 1], st.pos[3 * k + 2]]);
      out.push({R: qmat(qmul(B.q, pq)), p: [B.p[0] + d[0], B.p[1] + d[1], B.p[2] + d[2]]});
    }
    return out;
  }
  function meshXYZ(parts) {
    var xs = [], ys = [], zs = [];
    groups.forEach(function (g) {
      var n = g.local.length / 3, x = new Float32Array(n), y = new Float32Array(n), z = new Float32Array(n), v = 0;
      g.parts.forEach(function (k, c) {
        var P = parts[k], R = P.R;
        for (var m = 0; m < g.counts[c]; m++, v++) {
          var a = g.local[3 * v], b = g.local[3 * v + 1], e = g.local[3 * v + 2];
          x[v] = R[0] * a + R[1] * b + R[2] * e + P.p[0];
          y[v] = R[3] * a + R[4] * b + R[5] * e + P.p[1];
          z[v] = R[6] * a + R[7] * b + R[8] * e + P.p[2];
        }
      });
      xs.push(x); ys.push(y); zs.push(z);
    });
    return [xs, ys, zs];
  }

  var ui = {
    play: document.getElementById("anim-play"), slider: document.getElementById("anim-slider"),
    engine: document.getElementById("anim-engine"), diff: document.getElementById("anim-diff"),
    factor: document.getElementById("anim-factor"), time: document.getElementById("anim-time"),
    note: document.getElementById("anim-note"),
  };
  ui.slider.max = String(nFrames - 1);

  var div = null, busy = false, pending = null, timer = null;

  function draw(f) {
    if (busy) { pending = f; return Promise.resolve(); }
    busy = true;
    var engine = ui.engine.value, other = ui.diff.value, factor = parseFloat(ui.factor.value);
    var bodies = bodyPoses(engine, f);
    var diffBodies = other && other !== engine ? bodyPoses(engine, f, other, factor) : null;
    var update = {x: [], y: [], z: [], i: [], j: [], k: [], visible: []}, traces = [], labels = null;
    function mesh(trace, g, xyz, visible) {
      update.x.push(xyz[0][g]); update.y.push(xyz[1][g]); update.z.push(xyz[2][g]);
      var empty = new Int32Array(0);
      update.i.push(visible ? groups[g].i : empty); update.j.push(visible ? groups[g].j : empty);
      update.k.push(visible ? groups[g].k : empty);
      update.visible.push(visible); traces.push(trace);
    }
    function line(trace, x, y, z) {
      update.x.push(x); update.y.push(y); update.z.push(z); update.i.push(null); update.j.push(null); update.k.push(null);
      update.visible.push(true); traces.push(trace);
    }
    var st = A.stages[frameStage[f]];
    ui.time.textContent = "t = " + frameT[f].toFixed(2) + " s, stage " + st.stage;
    ui.note.textContent = "";
    if (bodies) {
      var parts = partPoses(bodies, f), xyz = meshXYZ(parts);
      for (var g = 0; g < 3; g++) mesh(g, g, xyz, true);
      var P = parts[0], o = rot(P.R, A.triad.origin), L = A.triad.length;
      o = [o[0] + P.p[0], o[1] + P.p[1], o[2] + P.p[2]];
      for (var a = 0; a < 3; a++) line(6 + a, [o[0], o[0] + L * P.R[a]], [o[1], o[1] + L * P.R[3 + a]], [o[2], o[2] + L * P.R[6 + a]]);
      var lx = [], ly = [], lz = [], lt = [];
      A.modules.forEach(function (m) {
        var c = parts[m[0]].p;
        lx.push(c[0]); ly.push(c[1]); lz.push(c[2] + 0.75 * A.edge); lt.push(m[1]);
      });
      line(9, lx, ly, lz);
      labels = lt;
    } else {
      ui.note.textContent = engine + " has no poses at this time (it did not complete)";
    }
    if (diffBodies) {
      var dxyz = meshXYZ(partPoses(diffBodies, f));
      for (var d = 0; d < 3; d++) mesh(3 + d, d, dxyz, true);
    } else {
      var none = new Float32Array(0), nothing = [[none, none, none], [none, none, none], [none, none, none]];
      for (var h = 0; h < 3; h++) mesh(3 + h, h, nothing, false);
      if (other && other !== engine && bodies) ui.note.textContent = other + " has no poses at this time";
    }
    var done = Plotly.restyle(div, update, traces);
    if (labels) done = done.then(function () { return Plotly.restyle(div, {text: [labels]}, [9]); });
    return done.then(function () {
      busy = false;
      if (pending !== null) { var p = pending; pending = null; return draw(p); }
    });
  }

  function frame() { return parseInt(ui.slider.value, 10); }
  function stop() { if (timer) { clearInterval(timer); timer = null; } ui.play.textContent = "\u25B6 play"; }
  ui.play.addEventListener("click", function () {
    if (timer) { stop(); return; }
    if (frame() >= nFrames - 1) ui.slider.value = "0";
    ui.play.textContent = "\u275A\u275A pause";
    timer = setInterval(function () {
      var f = frame() + 1;
      if (f >= nFrames) { stop(); return; }
      ui.slider.value = String(f);
      draw(f);
    }, 1000 / A.rate);
  });
  ui.slider.addEventListener("input", function () { draw(frame()); });
  ui.engine.addEventListener("change", function () { draw(frame()); });
  ui.diff.addEventListener("change", function () {
    var e = ui.diff.value;
    if (e && A.factors[e]) ui.factor.value = A.factors[e];
    draw(frame());
  });
  ui.factor.addEventListener("change", function () { draw(frame()); });

  // stage boundaries and docking events on the time slider
  var ticks = document.getElementById("anim-ticks");
  function frameAt(t) {
    var best = 0;
    for (var f = 0; f < nFrames; f++) if (Math.abs(frameT[f] - t) < Math.abs(frameT[best] - t)) best = f;
    return best;
  }
  function tick(t, cls, label, title) {
    var el = document.createElement("span");
    el.className = "tick " + cls;
    el.style.left = "calc(8px + (100% - 16px) * " + (nFrames > 1 ? frameAt(t) / (nFrames - 1) : 0) + ")";
    el.textContent = label;
    el.title = title;
    ticks.appendChild(el);
  }
  A.stageStarts.forEach(function (t, k) { tick(t, "stage", "stage " + (k + 1), "stage " + (k + 1) + " starts at t = " + t + " s"); });
  A.events.forEach(function (ev) { tick(ev.t, "event", "\u2693", "t = " + ev.t + " s: " + ev.text); });

  // called by the figure's script once the scene is drawn (reports/plotlyjs.py figure_div, after=)
  // the URL fragment "#animation/frame=150/engine=dart/diff=rw/factor=1000" opens a given state
  window.msrAnimationStart = function (plotDiv) {
    div = plotDiv;
    var f = 0, parts = decodeURIComponent(location.hash.slice(1)).split("/");
    if (parts[0] === "animation") {
      parts.slice(1).forEach(function (kv) {
        var m = kv.split("="), key = m[0], value = m[1];
        if (key === "frame") f = Math.max(0, Math.min(nFrames - 1, parseInt(value, 10) || 0));
        else if (key === "engine" && poses[value]) ui.engine.value = value;
        else if (key === "diff" && poses[value]) { ui.diff.value = value; ui.factor.value = A.factors[value] || "1"; }
        else if (key === "factor" && ui.factor.querySelector('option[value="' + value + '"]')) ui.factor.value = value;
      });
      ui.slider.value = String(f);
    }
    return draw(f);
  };
})();
