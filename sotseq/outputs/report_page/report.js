// report.html of a sotseq run: Gantt chart (Fig. 3), error norms (Fig. 4), one time
// cursor shared with the embedded 3D replay, constraint and summary tables. Plain SVG
// and DOM, no library, no network.
(function () {
  "use strict";
  const data = JSON.parse(document.getElementById("sotseq-data").textContent);
  const NS = "http://www.w3.org/2000/svg";
  const MAIN = ["#b22222", "#f5d547"];
  const OPTIONAL = ["#1f3f8f", "#7fd6ef"];
  const RELATION = {
    "begin-begin": ["#c51b7d", "I", "I"],
    "regulated-begin": ["#1a9850", "R", "I"],
    "regulated-end": ["#7b3294", "R", "F"],
    "end-begin": ["#111111", "F", "I"],
    "end-end": ["#e66101", "F", "F"],
  };
  const TAB10 = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2",
    "#7f7f7f", "#bcbd22", "#17becf"];
  const LEFT = 240;  // label column of both charts, so that their time axes line up
  const RIGHT = 18;
  const ROW = 20;
  const duration = data.duration > 0 ? data.duration : 1;
  const tasks = data.tasks;
  const byName = {};
  tasks.forEach(function (t, k) { byName[t.name] = k; });
  const groups = [];
  tasks.forEach(function (t, k) {
    let g = groups.find(function (x) { return x.name === t.group; });
    if (!g) { g = {name: t.group, tasks: []}; groups.push(g); }
    g.tasks.push(k);
  });
  const tooltip = document.getElementById("tooltip");
  const slider = document.getElementById("cursor");
  const timeOut = document.getElementById("cursor-time");
  const frame = document.getElementById("replay");
  let cursorT = 0;
  let cursorLines = [];

  function svgEl(tag, attrs, parent) {
    const e = document.createElementNS(NS, tag);
    for (const key in attrs) { e.setAttribute(key, attrs[key]); }
    if (parent) { parent.appendChild(e); }
    return e;
  }
  function htmlEl(tag, text, parent, cls) {
    const e = document.createElement(tag);
    if (text !== undefined && text !== null) { e.textContent = text; }
    if (cls) { e.className = cls; }
    if (parent) { parent.appendChild(e); }
    return e;
  }
  function num(v, digits) {
    if (v === null || v === undefined) { return "—"; }
    const a = Math.abs(v);
    if (a !== 0 && (a < 1e-3 || a >= 1e5)) { return v.toExponential(digits === undefined ? 3 : digits); }
    return v.toFixed(digits === undefined ? 3 : digits);
  }
  function niceTicks(max, count) {
    const raw = max / Math.max(count, 1);
    const mag = Math.pow(10, Math.floor(Math.log10(raw)));
    const step = [1, 2, 5, 10].map(function (m) { return m * mag; })
      .find(function (s) { return s >= raw; });
    const out = [];
    for (let v = 0; v <= max * (1 + 1e-9); v += step) { out.push(v); }
    return out;
  }
  function width(container) { return Math.max(container.clientWidth, LEFT + 200); }
  function xOf(t, w) { return LEFT + (t / duration) * (w - LEFT - RIGHT); }
  function tOf(x, w) { return ((x - LEFT) / (w - LEFT - RIGHT)) * duration; }

  // -- tooltip ---------------------------------------------------------------------------
  function showTip(event, build) {
    tooltip.replaceChildren();
    build(tooltip);
    tooltip.hidden = false;
    const pad = 14;
    let x = event.clientX + pad;
    let y = event.clientY + pad;
    const box = tooltip.getBoundingClientRect();
    if (x + box.width > window.innerWidth) { x = event.clientX - pad - box.width; }
    if (y + box.height > window.innerHeight) { y = event.clientY - pad - box.height; }
    tooltip.style.left = Math.max(0, x) + "px";
    tooltip.style.top = Math.max(0, y) + "px";
  }
  function hideTip() { tooltip.hidden = true; }
  function tipRows(parent, rows) {
    const table = htmlEl("table", null, parent);
    rows.forEach(function (r) {
      const tr = htmlEl("tr", null, table);
      htmlEl("td", r[0], tr);
      htmlEl("td", r[1], tr);
    });
  }
  function taskTip(task) {
    return function (box) {
      htmlEl("b", task.name, box);
      htmlEl("div", task.type + ", " + task.group + ", priority " + task.priority + ", " +
        (task.optional ? "optional" : "main") + " task, ε = " + task.tolerance, box);
      const rows = [
        ["tI (entry)", num(task.tI) + " s"],
        ["tR (regulated)", task.tR === null ? "not regulated" : num(task.tR) + " s"],
        ["tF (removal)", num(task.tF) + " s"],
        ["λI, λF, β", num(task.lambda_i) + " /s, " + num(task.lambda_f) + " /s, " + num(task.beta)],
      ];
      const b = task.binding;
      rows.push(["binding constraint", b === null ? "none" : b.name + ": g = " + num(b.value, 4) +
        " " + b.unit + (b.holds ? "" : " (VIOLATED)")]);
      tipRows(box, rows);
    };
  }

  // -- time cursor -----------------------------------------------------------------------
  function cursorLine(svg, top, bottom, w) {
    const line = svgEl("line", {class: "cursor-line", y1: top, y2: bottom}, svg);
    cursorLines.push({line: line, w: w});
  }
  function drawCursor() {
    cursorLines.forEach(function (c) {
      const x = xOf(cursorT, c.w);
      c.line.setAttribute("x1", x);
      c.line.setAttribute("x2", x);
    });
  }
  function draggable(svg, w, top, bottom) {
    function at(event) {
      const r = svg.getBoundingClientRect();
      const x = (event.clientX - r.left) * (w / r.width);
      const y = event.clientY - r.top;
      if (x < LEFT || y < top || y > bottom) { return null; }
      return tOf(x, w);
    }
    svg.addEventListener("pointerdown", function (event) {
      const t = at(event);
      if (t !== null) { setCursor(t); }
    });
    svg.addEventListener("pointermove", function (event) {
      if (event.buttons & 1) {
        const t = at(event);
        if (t !== null) { setCursor(t); }
      }
    });
  }
  function timeAxis(svg, w, top, bottom, labels) {
    const axis = svgEl("g", {class: "axis"}, svg);
    niceTicks(duration, Math.max(2, Math.floor((w - LEFT) / 80))).forEach(function (t) {
      const x = xOf(t, w);
      svgEl("line", {x1: x, x2: x, y1: top, y2: bottom}, axis);
      if (labels) {
        const label = svgEl("text", {x: x, y: bottom + 13, "text-anchor": "middle"}, axis);
        label.textContent = (Math.round(t * 1000) / 1000) + (t === 0 ? " s" : "");
      }
    });
    const end = xOf(duration, w);
    svgEl("line", {x1: end, x2: end, y1: top, y2: bottom, stroke: "#000",
      "stroke-dasharray": "2,3"}, svg);
  }

  // -- Gantt chart (Fig. 3) --------------------------------------------------------------
  function drawGantt() {
    const box = document.getElementById("gantt");
    box.replaceChildren();
    const w = width(box);
    const rows = [];
    groups.forEach(function (g) { g.tasks.forEach(function (k) { rows.push(k); }); });
    const rowOf = {};
    rows.forEach(function (k, i) { rowOf[k] = i; });
    const top = 8;
    const bottom = top + rows.length * ROW;
    const h = bottom + 22;
    const svg = svgEl("svg", {viewBox: "0 0 " + w + " " + h, height: h}, box);
    const defs = svgEl("defs", {}, svg);
    const hatch = svgEl("pattern", {id: "unregulated", width: 6, height: 6,
      patternUnits: "userSpaceOnUse", patternTransform: "rotate(45)"}, defs);
    svgEl("rect", {width: 6, height: 6, fill: "#777"}, hatch);
    svgEl("line", {x1: 0, y1: 0, x2: 0, y2: 6, stroke: "#fff", "stroke-width": 2}, hatch);
    for (const kind in RELATION) {
      const marker = svgEl("marker", {id: "arrow-" + kind, viewBox: "0 0 10 10", refX: 9,
        refY: 5, markerWidth: 6, markerHeight: 6, orient: "auto-start-reverse"}, defs);
      svgEl("path", {d: "M0,0 L10,5 L0,10 z", fill: RELATION[kind][0]}, marker);
    }
    let first = 0;
    groups.forEach(function (g, gi) {
      const y0 = top + first * ROW;
      const y1 = y0 + g.tasks.length * ROW;
      if (gi % 2 === 0) { svgEl("rect", {x: 0, y: y0, width: w, height: y1 - y0, fill: "#f3f3f3"}, svg); }
      const label = svgEl("text", {x: 6, y: (y0 + y1) / 2 + 4, class: "group-label"}, svg);
      label.textContent = g.name;
      first += g.tasks.length;
    });
    timeAxis(svg, w, top, bottom, true);
    rows.forEach(function (k, i) {
      const task = tasks[k];
      const y = top + i * ROW;
      const name = svgEl("text", {x: LEFT - 6, y: y + ROW / 2 + 4, "text-anchor": "end"}, svg);
      name.textContent = task.name;
      const colours = task.optional ? OPTIONAL : MAIN;
      const g = svgEl("g", {class: "bar", "data-task": task.name}, svg);
      const bar = {y: y + 3, height: ROW - 6, stroke: "#000", "stroke-width": 0.8};
      const x0 = xOf(task.tI, w);
      const xF = xOf(task.tF, w);
      if (task.tR === null) {
        svgEl("rect", Object.assign({x: x0, width: Math.max(xF - x0, 1.5), fill: "url(#unregulated)"}, bar), g);
      } else {
        const xR = xOf(task.tR, w);
        svgEl("rect", Object.assign({x: x0, width: Math.max(xR - x0, 0.5), fill: colours[0]}, bar), g);
        svgEl("rect", Object.assign({x: xR, width: Math.max(xF - xR, 0.5), fill: colours[1]}, bar), g);
      }
      g.addEventListener("mouseenter", function (event) { showTip(event, taskTip(task)); });
      g.addEventListener("mousemove", function (event) { showTip(event, taskTip(task)); });
      g.addEventListener("mouseleave", hideTip);
    });
    data.relations.forEach(function (r) {
      const style = RELATION[r.type];
      if (!style) { return; }
      const a = tasks[byName[r.before]];
      const b = tasks[byName[r.after]];
      const event = {I: "tI", R: "tR", F: "tF"};
      const ta = a[event[style[1]]];
      const tb = b[event[style[2]]];
      if (ta === null || tb === null) { return; }
      const ya = top + rowOf[byName[r.before]] * ROW + ROW / 2;
      const yb = top + rowOf[byName[r.after]] * ROW + ROW / 2;
      const path = svgEl("path", {d: "M" + xOf(ta, w) + "," + ya + " L" + xOf(tb, w) + "," + yb,
        stroke: style[0], "stroke-width": 1.2, fill: "none", "marker-end": "url(#arrow-" + r.type + ")",
        "pointer-events": "none", opacity: 0.8}, svg);
      svgEl("title", {}, path).textContent = r.before + " " + r.type + " " + r.after;
    });
    cursorLine(svg, top, bottom, w);
    draggable(svg, w, top, bottom);
  }

  // -- error norms (Fig. 4) --------------------------------------------------------------
  function nearest(times, t) {
    let lo = 0;
    let hi = times.length - 1;
    while (hi - lo > 1) {
      const mid = (lo + hi) >> 1;
      if (times[mid] <= t) { lo = mid; } else { hi = mid; }
    }
    return Math.abs(times[hi] - t) < Math.abs(times[lo] - t) ? hi : lo;
  }
  function drawErrors() {
    const box = document.getElementById("errors");
    box.replaceChildren();
    const log = document.getElementById("log-scale").checked;
    const w = width(box);
    const times = data.curves.t;
    groups.forEach(function (g) {
      const values = [];
      g.tasks.forEach(function (k) {
        data.curves.errors[k].forEach(function (v) { if (v !== null && (!log || v > 0)) { values.push(v); } });
        if (!log || tasks[k].tolerance > 0) { values.push(tasks[k].tolerance); }
      });
      let lo = 0;
      let hi = values.length ? Math.max.apply(null, values) : 1;
      if (log) {
        const positive = values.filter(function (v) { return v > 0; });
        lo = positive.length ? Math.pow(10, Math.floor(Math.log10(Math.min.apply(null, positive)))) : 1e-6;
        hi = Math.max(hi, lo * 10);
      }
      hi = hi > 0 ? hi * 1.05 : 1;
      const top = 18;
      const bottom = top + Math.max(110, g.tasks.length * 15 + 10);
      const h = bottom + 22;
      const yOf = log
        ? function (v) { return bottom - (Math.log10(Math.max(v, lo)) - Math.log10(lo)) / (Math.log10(hi) - Math.log10(lo)) * (bottom - top); }
        : function (v) { return bottom - (v - lo) / (hi - lo) * (bottom - top); };
      const svg = svgEl("svg", {viewBox: "0 0 " + w + " " + h, height: h, "data-group": g.name}, box);
      svgEl("text", {x: 6, y: 13, class: "group-label"}, svg).textContent = g.name;
      timeAxis(svg, w, top, bottom, true);
      const grid = svgEl("g", {class: "grid"}, svg);
      const ticks = log ? [] : niceTicks(hi, 4);
      if (log) { for (let d = lo; d <= hi * 1.0001; d *= 10) { ticks.push(d); } }
      ticks.forEach(function (v) {
        const y = yOf(v);
        svgEl("line", {x1: LEFT, x2: w - RIGHT, y1: y, y2: y}, grid);
        svgEl("text", {x: LEFT - 4, y: y + 4, "text-anchor": "end"}, svg).textContent =
          log ? v.toExponential(0) : (Math.round(v * 1e6) / 1e6).toString();
      });
      g.tasks.forEach(function (k, i) {
        const colour = TAB10[i % TAB10.length];
        const task = tasks[k];
        let d = "";
        let pen = false;
        data.curves.errors[k].forEach(function (v, p) {
          if (v === null || (log && v <= 0)) { pen = false; return; }
          d += (pen ? "L" : "M") + xOf(times[p], w).toFixed(1) + "," + yOf(v).toFixed(1);
          pen = true;
        });
        if (d) {
          const path = svgEl("path", {d: d, stroke: colour, "stroke-width": 1.4, fill: "none",
            "data-task": task.name}, svg);
          svgEl("title", {}, path).textContent = task.name;
        }
        if (task.tolerance > 0 || !log) {
          const y = yOf(task.tolerance);
          svgEl("line", {x1: xOf(task.tI, w), x2: xOf(task.tF, w), y1: y, y2: y, stroke: colour,
            "stroke-dasharray": "4,3", "stroke-width": 0.8}, svg);
        }
        const ly = top + 8 + i * 15;
        svgEl("line", {x1: 8, x2: 26, y1: ly, y2: ly, stroke: colour, "stroke-width": 2}, svg);
        svgEl("text", {x: 30, y: ly + 4}, svg).textContent = task.name;
      });
      cursorLine(svg, top, bottom, w);
      draggable(svg, w, top, bottom);
      svg.addEventListener("mousemove", function (event) {
        const r = svg.getBoundingClientRect();
        const x = (event.clientX - r.left) * (w / r.width);
        if (x < LEFT || x > w - RIGHT) { hideTip(); return; }
        const p = nearest(times, tOf(x, w));
        showTip(event, function (tip) {
          htmlEl("b", "t = " + num(times[p]) + " s", tip);
          tipRows(tip, g.tasks.map(function (k) {
            const v = data.curves.errors[k][p];
            return [tasks[k].name, v === null ? "not in the stack" : "‖e‖ = " + num(v, 4)];
          }));
        });
      });
      svg.addEventListener("mouseleave", hideTip);
    });
  }

  // -- tables ----------------------------------------------------------------------------
  function drawSummary() {
    const table = document.getElementById("summary");
    data.summary.forEach(function (row) {
      const tr = htmlEl("tr", null, table);
      htmlEl("th", row[0], tr);
      htmlEl("td", row[1], tr);
    });
    const link = document.getElementById("mission-link");
    if (data.mission_file) {
      link.append("mission " + data.mission + ": ");
      const a = htmlEl("a", data.mission_file.path, link);
      a.href = data.mission_file.href;
    } else {
      link.textContent = "mission " + data.mission + " (no mission file)";
    }
  }
  function drawConstraints() {
    const table = document.getElementById("constraints");
    table.replaceChildren();
    const perTask = document.getElementById("per-task").checked;
    const binding = new Set(tasks.map(function (t) { return t.binding && t.binding.name; }));
    const head = htmlEl("tr", null, table);
    ["constraint", "task", "kind", "g", "unit", "holds"].forEach(function (c) { htmlEl("th", c, head); });
    data.constraints.forEach(function (c) {
      if (c.task !== null && !perTask) { return; }
      const tr = htmlEl("tr", null, table, (c.holds ? "" : "violated") + (binding.has(c.name) ? " binding" : ""));
      htmlEl("td", c.name + (binding.has(c.name) ? " (binding)" : ""), tr);
      htmlEl("td", c.task === null ? "" : c.task, tr);
      htmlEl("td", c.kind, tr);
      htmlEl("td", num(c.value, 4), tr, "num");
      htmlEl("td", c.unit, tr);
      htmlEl("td", c.holds ? "yes" : "NO", tr);
    });
  }

  // -- replay: one seek request in flight at a time --------------------------------------
  let replayReady = false;
  let seeking = false;
  let sent = null;
  function seekReplay() {
    if (!frame || !replayReady || seeking || sent === cursorT) { return; }
    seeking = true;
    sent = cursorT;
    frame.contentWindow.postMessage({sotseq: "seek", t: cursorT, gui: false}, "*");
  }
  window.addEventListener("message", function (event) {
    if (!frame || event.source !== frame.contentWindow || !event.data) { return; }
    if (event.data.sotseq === "ready") {
      replayReady = true;
      document.body.dataset.replayReady = "1";
      seekReplay();
    } else if (event.data.sotseq === "seeked") {
      seeking = false;
      document.body.dataset.replayTime = String(event.data.t);
      seekReplay();
    }
  });

  function setCursor(t) {
    cursorT = Math.max(0, Math.min(duration, Number(t)));
    slider.value = String(cursorT);
    timeOut.textContent = cursorT.toFixed(3) + " s";
    document.body.dataset.cursor = String(cursorT);
    drawCursor();
    seekReplay();
  }
  window.sotseqSetCursor = setCursor;

  let playing = false;
  let last = 0;
  const play = document.getElementById("play");
  function tick(now) {
    if (!playing) { return; }
    const next = cursorT + (now - last) / 1000;
    last = now;
    setCursor(next);
    if (next >= duration) { stop(); } else { requestAnimationFrame(tick); }
  }
  function stop() { playing = false; play.textContent = "play"; }
  play.addEventListener("click", function () {
    if (playing) { stop(); return; }
    if (cursorT >= duration) { setCursor(0); }
    playing = true;
    play.textContent = "pause";
    last = performance.now();
    requestAnimationFrame(tick);
  });

  function drawCharts() {
    cursorLines = [];
    drawGantt();
    drawErrors();
    drawCursor();
  }
  slider.max = String(duration);
  slider.addEventListener("input", function () { setCursor(Number(slider.value)); });
  document.getElementById("log-scale").addEventListener("change", drawCharts);
  document.getElementById("per-task").checked = true;
  document.getElementById("per-task").addEventListener("change", drawConstraints);
  let resize = null;
  window.addEventListener("resize", function () {
    clearTimeout(resize);
    resize = setTimeout(drawCharts, 150);
  });
  drawSummary();
  drawCharts();
  drawConstraints();
  setCursor(0);
  document.body.dataset.reportReady = "1";
})();
