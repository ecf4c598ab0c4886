// Drawing the game scene of Fig. S1 on a canvas: road (the vehicle's path, +y), crossing (the
// pedestrian's path, +x), conflict area, start and destination markers, both players as their
// hitboxes (Table S1). Shared by the play page and the viewer. Coordinates are the game's own
// (metres; conflict point at the origin); `orientation` "vertical" turns the scene a quarter.
"use strict";

const Scene = (() => {
  const COLORS = {
    ground: "#e6eedf", road: "#5a5f66", edge: "#f4f4f4", path: "#d9cfb8", zebra: "#ffffff",
    conflict: "rgba(230, 90, 40, 0.35)", conflictEdge: "#d0501e", ped: "#1f6fd1",
    veh: "#c62828", you: "#111", text: "#222", finish: "#1b1b1b", start: "#444",
    trailPed: "rgba(31,111,209,0.35)", trailVeh: "rgba(198,40,40,0.35)",
  };
  const BOUNDS = { x0: -18, x1: 7, y0: -34, y1: 8 };

  function transform(orientation) {
    // world (x, y) -> scene (u, v), v pointing up
    return orientation === "vertical" ? (x, y) => [y, -x] : (x, y) => [x, y];
  }

  function setup(canvas, orientation) {
    const ctx = canvas.getContext("2d");
    const t = transform(orientation);
    const corners = [[BOUNDS.x0, BOUNDS.y0], [BOUNDS.x1, BOUNDS.y0], [BOUNDS.x0, BOUNDS.y1],
                     [BOUNDS.x1, BOUNDS.y1]].map(([x, y]) => t(x, y));
    const us = corners.map(c => c[0]), vs = corners.map(c => c[1]);
    const u0 = Math.min(...us), u1 = Math.max(...us), v0 = Math.min(...vs), v1 = Math.max(...vs);
    const W = canvas.width, H = canvas.height, m = 8;
    const k = Math.min((W - 2 * m) / (u1 - u0), (H - 2 * m) / (v1 - v0));
    const ox = (W - k * (u1 - u0)) / 2 - k * u0, oy = (H + k * (v1 - v0)) / 2 + k * v0;
    const px = (x, y) => { const [u, v] = t(x, y); return [ox + k * u, oy - k * v]; };
    return { ctx, px, k, W, H, ox, oy };
  }

  // a world-axis-aligned rectangle centred at (cx, cy), w along x, h along y
  function rect(S, cx, cy, w, h) {
    const a = S.px(cx - w / 2, cy - h / 2), b = S.px(cx + w / 2, cy + h / 2);
    return [Math.min(a[0], b[0]), Math.min(a[1], b[1]), Math.abs(b[0] - a[0]), Math.abs(b[1] - a[1])];
  }

  function background(S, layout, initial) {
    const c = S.ctx;
    c.fillStyle = COLORS.ground; c.fillRect(0, 0, S.W, S.H);
    const roadW = 8;
    c.fillStyle = COLORS.road;
    c.fillRect(...rect(S, 0, (BOUNDS.y0 + BOUNDS.y1) / 2, roadW, BOUNDS.y1 - BOUNDS.y0));
    c.fillStyle = COLORS.path;
    c.fillRect(...rect(S, (BOUNDS.x0 + BOUNDS.x1) / 2, 0, BOUNDS.x1 - BOUNDS.x0, 2.6));
    // zebra crossing where the path crosses the road
    c.fillStyle = COLORS.zebra;
    for (let x = -roadW / 2 + 0.4; x < roadW / 2; x += 1.0) c.fillRect(...rect(S, x + 0.25, 0, 0.5, 2.6));
    // road edges
    c.strokeStyle = COLORS.edge; c.lineWidth = Math.max(1, S.k * 0.15);
    for (const ex of [-roadW / 2, roadW / 2]) {
      c.beginPath(); c.moveTo(...S.px(ex, BOUNDS.y0)); c.lineTo(...S.px(ex, BOUNDS.y1)); c.stroke();
    }
    // conflict area: where the two players' paths (their hitboxes' sweeps) overlap
    const cw = layout.veh.w, ch = layout.ped.h;
    c.fillStyle = COLORS.conflict; c.fillRect(...rect(S, 0, 0, cw, ch));
    c.strokeStyle = COLORS.conflictEdge; c.lineWidth = 2; c.strokeRect(...rect(S, 0, 0, cw, ch));
    // destinations (squares in Fig. S1) and finish lines
    c.strokeStyle = COLORS.finish; c.lineWidth = 3;
    line(S, layout.ped.dest, -1.3, layout.ped.dest, 1.3);
    line(S, -roadW / 2, layout.veh.dest, roadW / 2, layout.veh.dest);
    // starts (circles in Fig. S1)
    if (initial) {
      c.strokeStyle = COLORS.start; c.lineWidth = 2;
      circle(S, initial[0], 0, 0.6); circle(S, 0, initial[1], 0.8);
    }
    c.fillStyle = COLORS.text; c.font = `${Math.max(12, Math.round(S.k * 0.9))}px system-ui, sans-serif`;
    const [lx, ly] = S.px(layout.veh.w / 2 + 0.4, -layout.ped.h / 2 - 1.2);
    c.fillText("conflict area", lx, ly);
  }

  function line(S, x0, y0, x1, y1) {
    const c = S.ctx; c.beginPath(); c.moveTo(...S.px(x0, y0)); c.lineTo(...S.px(x1, y1)); c.stroke();
  }
  function circle(S, x, y, r) {
    const c = S.ctx, [cx, cy] = S.px(x, y); c.beginPath(); c.arc(cx, cy, r * S.k, 0, 2 * Math.PI); c.stroke();
  }

  function trail(S, states, upto, color, role) {
    const c = S.ctx; c.fillStyle = color;
    for (let i = 0; i <= upto && i < states.length; i += 2) {
      const s = states[i];
      const [x, y] = role === "ped" ? S.px(s[0], 0) : S.px(0, s[2]);
      c.beginPath(); c.arc(x, y, Math.max(1.5, S.k * 0.12), 0, 2 * Math.PI); c.fill();
    }
  }

  function players(S, layout, s, you) {
    const c = S.ctx;
    c.fillStyle = COLORS.veh; c.fillRect(...rect(S, 0, s[2], layout.veh.w, layout.veh.h));
    c.fillStyle = COLORS.ped; c.fillRect(...rect(S, s[0], 0, layout.ped.w, layout.ped.h));
    c.font = `bold ${Math.max(13, Math.round(S.k * 1.0))}px system-ui, sans-serif`;
    c.fillStyle = COLORS.you;
    const label = (role, x, y) => {
      const t = you === role ? "YOU" : (role === "ped" ? "P" : "V");
      const [u, v] = S.px(x, y); c.fillText(t, u + 6, v - 6);
    };
    label("ped", s[0] + layout.ped.w / 2, layout.ped.h / 2);
    label("veh", layout.veh.w / 2, s[2] + layout.veh.h / 2);
  }

  // draw(canvas, {layout, state, initial, orientation, you, trail: [states], upto, banner})
  function draw(canvas, o) {
    // the horizontal scene is tall, the vertical one wide: turn the canvas to match
    const wide = o.orientation === "vertical";
    if ((canvas.width > canvas.height) !== wide && canvas.width !== canvas.height) {
      const w = canvas.width; canvas.width = canvas.height; canvas.height = w;
    }
    const S = setup(canvas, o.orientation || "horizontal");
    // the world-to-canvas map, for tests that check what is drawn where
    canvas.dataset.k = S.k; canvas.dataset.ox = S.ox; canvas.dataset.oy = S.oy;
    canvas.dataset.orientation = o.orientation || "horizontal";
    background(S, o.layout, o.initial);
    if (o.trail) {
      trail(S, o.trail, o.upto, COLORS.trailPed, "ped");
      trail(S, o.trail, o.upto, COLORS.trailVeh, "veh");
    }
    if (o.state) players(S, o.layout, o.state, o.you);
    if (o.banner) {
      const c = S.ctx; c.fillStyle = "rgba(255,255,255,0.85)"; c.fillRect(0, 0, S.W, 30);
      c.fillStyle = COLORS.text; c.font = "bold 16px system-ui, sans-serif"; c.fillText(o.banner, 8, 21);
    }
  }

  const DEFAULT_LAYOUT = {
    ped: { v_max: 3.0, dest: 2.5, w: 1.0, h: 2.0 }, veh: { v_max: 6.0, dest: 5.0, w: 2.0, h: 4.0 },
    conflict: [1.5, 3.0], dt: 0.05, r_ini: 50, r_first: 50,
  };
  return { draw, COLORS, DEFAULT_LAYOUT };
})();
