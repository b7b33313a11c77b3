// The SwarmGear dashboard: studies, one study (convergence, parameters, terms, sweep table, the
// swarm itself), and a comparison of two. Plain JavaScript over the server's /api/v1/ (see the
// README); charts by Apache ECharts. Everything that came from a request (labels, names, messages)
// goes into the page as text nodes, never as markup, and never into a chart's own HTML.
"use strict";

const state = { info: null, timers: [], charts: [], token: sessionStorage.getItem("swarmgear-token") || "" };

// ---- small helpers ------------------------------------------------------------------------

/** Builds an element; string children become text nodes (so nothing is parsed as markup). */
function el(tag, attrs, ...children) {
  const node = document.createElement(tag);
  for (const [key, value] of Object.entries(attrs || {})) {
    if (value === undefined || value === null || value === false) continue;
    if (key === "class") node.className = value;
    else if (key === "dataset") Object.assign(node.dataset, value);
    else if (key.startsWith("on")) node.addEventListener(key.slice(2), value);
    else node.setAttribute(key, value === true ? "" : String(value));
  }
  for (const child of children.flat()) {
    if (child === undefined || child === null || child === false) continue;
    node.append(child instanceof Node ? child : document.createTextNode(String(child)));
  }
  return node;
}

/** A proto3-JSON number (64-bit integers come as strings, non-finite doubles as names). */
function num(value) {
  if (value === null || value === undefined || value === "") return NaN;
  return Number(value);
}

function fmt(value, digits = 6) {
  const v = num(value);
  if (Number.isNaN(v)) return "–";
  if (!Number.isFinite(v)) return v > 0 ? "∞" : "−∞";
  if (v !== 0 && (Math.abs(v) >= 1e6 || Math.abs(v) < 1e-3)) return v.toExponential(digits - 1);
  return Number(v.toPrecision(digits)).toString();
}

function age(timestamp) {
  const ms = Date.now() - Date.parse(timestamp);
  if (!Number.isFinite(ms)) return "–";
  const s = Math.max(0, Math.round(ms / 1000));
  if (s < 60) return `${s} s`;
  if (s < 3600) return `${Math.round(s / 60)} min`;
  if (s < 86400) return `${(s / 3600).toFixed(1)} h`;
  return `${(s / 86400).toFixed(1)} d`;
}

const short = (name, prefix) => String(name || "").replace(prefix, "").toLowerCase();
const studyId = (name) => String(name || "").replace(/^studies\//, "");

function showError(message) {
  const box = document.getElementById("error");
  box.textContent = message;
  box.hidden = !message;
}

async function api(path, options = {}) {
  const headers = Object.assign({}, options.headers || {});
  if (state.token) headers.Authorization = `Bearer ${state.token}`;
  const response = await fetch(path, Object.assign({}, options, { headers }));
  let body = null;
  try { body = await response.json(); } catch (_) { body = null; }
  if (!response.ok) {
    const e = new Error((body && body.error && body.error.message) || `${response.status} ${response.statusText}`);
    e.status = response.status;
    e.code = body && body.error && body.error.code;
    if (response.status === 401) askForToken();
    throw e;
  }
  return body;
}

function askForToken() {
  const form = document.getElementById("token-form");
  form.hidden = false;
  form.onsubmit = (event) => {
    event.preventDefault();
    state.token = document.getElementById("token-input").value.trim();
    sessionStorage.setItem("swarmgear-token", state.token);
    form.hidden = true;
    route();
  };
}

function every(ms, fn) {
  const id = setInterval(fn, ms);
  state.timers.push(id);
}

function chart(container, option) {
  const c = echarts.init(container, null, { renderer: "canvas" });
  c.setOption(Object.assign({ animation: false }, option));
  state.charts.push(c);
  return c;
}

function markReady(view, extra = {}) {
  document.body.dataset.ready = view;
  Object.assign(document.body.dataset, extra);
}

// ---- routing ------------------------------------------------------------------------------

function reset() {
  state.timers.forEach(clearInterval);
  state.timers = [];
  state.charts.forEach((c) => c.dispose());
  state.charts = [];
  delete document.body.dataset.ready;
  showError("");
}

async function route() {
  reset();
  const view = document.getElementById("view");
  view.replaceChildren();
  const parts = location.hash.replace(/^#\/?/, "").split("/").filter(Boolean).map(decodeURIComponent);
  try {
    if (!state.info) {
      state.info = await api("/api/v1/info");
      const store = state.info.store.backend ? `store: ${state.info.store.backend}` : `no store: ${state.info.store.problem}`;
      document.getElementById("server-info").textContent = `v${state.info.version} · ${store}`;
    }
    if (parts[0] === "study" && parts[1]) await studyView(view, parts[1]);
    else if (parts[0] === "compare" && parts[1] && parts[2]) await compareView(view, parts[1], parts[2]);
    else await studiesView(view);
  } catch (e) {
    showError(e.message);
    markReady("error");
  }
}

window.addEventListener("hashchange", route);
window.addEventListener("resize", () => state.charts.forEach((c) => c.resize()));
document.addEventListener("DOMContentLoaded", route);

// ---- the studies list ---------------------------------------------------------------------

const COLUMNS = [
  ["name", "Study", (s) => s.displayName || studyId(s.name)],
  ["kind", "Kind", (s) => short(s.kind, "STUDY_KIND_")],
  ["scenario", "Labels", (s) => Object.entries(s.labels || {}).map(([k, v]) => `${k}=${v}`).join(" ")],
  ["state", "State", (s) => short(s.state, "STUDY_STATE_")],
  ["best", "Best objective", (s) => num(s.bestObjective)],
  ["evaluations", "Evaluations", (s) => num(s.evaluations)],
  ["age", "Created", (s) => -Date.parse(s.createTime)],
];

async function studiesView(view) {
  const filters = { kind: "", state: "", label: "" };
  let sort = { key: "age", desc: false };
  const kind = el("select", { id: "filter-kind" }, el("option", { value: "" }, "any kind"),
    ["formation", "sweep", "gait", "mission", "calibration"].map((k) => el("option", { value: k }, k)));
  const st = el("select", { id: "filter-state" }, el("option", { value: "" }, "any state"),
    ["queued", "running", "succeeded", "failed", "cancelled"].map((k) => el("option", { value: k }, k)));
  const label = el("input", { id: "filter-label", placeholder: "label key=value" });
  const table = el("table", { id: "studies" });
  view.append(el("h1", {}, "Studies"), el("div", { class: "filters" }, kind, st, label), table);

  let studies = [];
  const progress = new Map();

  async function load() {
    const q = new URLSearchParams({ page_size: "1000" });
    if (filters.kind) q.set("kind", filters.kind);
    if (filters.state) q.set("state", filters.state);
    if (filters.label) q.append("label", filters.label);
    const page = await api(`/api/v1/studies?${q}`);
    studies = page.studies || [];
    const live = studies.filter((s) => /RUNNING|QUEUED/.test(s.state));
    await Promise.all(live.map(async (s) => {
      try {
        const op = await api(`/api/v1/studies/${encodeURIComponent(studyId(s.name))}/operation`);
        progress.set(s.name, op.metadata || {});
      } catch (_) { /* the row shows no bar */ }
    }));
    draw();
  }

  function draw() {
    const column = COLUMNS.find((c) => c[0] === sort.key);
    const rows = studies.slice().sort((a, b) => {
      const x = column[2](a), y = column[2](b);
      const order = typeof x === "number" ? (Number.isNaN(x) ? 1 : Number.isNaN(y) ? -1 : x - y) : String(x).localeCompare(String(y));
      return sort.desc ? -order : order;
    });
    const head = el("tr", {}, COLUMNS.map(([key, title]) => el("th", {
      class: key === sort.key ? (sort.desc ? "sorted desc" : "sorted") : null,
      onclick: () => { sort = { key, desc: sort.key === key ? !sort.desc : false }; draw(); },
    }, title)), el("th", {}, "Progress"));
    const body = rows.map((s) => {
      const id = studyId(s.name);
      const meta = progress.get(s.name);
      const done = meta ? num(meta.evaluationsDone) : NaN, budget = meta ? num(meta.evaluationsBudget) : NaN;
      const pct = budget > 0 ? Math.min(100, (100 * done) / budget) : NaN;
      return el("tr", { dataset: { study: id } },
        el("td", {}, el("a", { href: `#/study/${encodeURIComponent(id)}` }, COLUMNS[0][2](s))),
        el("td", {}, COLUMNS[1][2](s)),
        el("td", { class: "labels" }, Object.entries(s.labels || {}).map(([k, v]) => el("span", {}, `${k}=${v}`))),
        el("td", { class: `state-${COLUMNS[3][2](s)}` }, COLUMNS[3][2](s)),
        el("td", { class: "num", dataset: { value: s.bestObjective ?? "" } }, fmt(s.bestObjective)),
        el("td", { class: "num" }, fmt(s.evaluations, 12)),
        el("td", {}, age(s.createTime)),
        el("td", {}, Number.isFinite(pct) ? el("span", { class: "progress", title: `${done} / ${budget}` }, el("span", { style: null })) : ""));
    });
    table.replaceChildren(el("thead", {}, head), el("tbody", {}, body));
    // Widths set through the CSSOM (the page's policy allows no inline style attributes).
    table.querySelectorAll("tbody tr").forEach((tr, i) => {
      const meta = progress.get(rows[i].name);
      const bar = tr.querySelector(".progress > span");
      if (bar && meta) bar.style.width = `${Math.min(100, (100 * num(meta.evaluationsDone)) / num(meta.evaluationsBudget))}%`;
    });
    markReady("studies", { count: String(studies.length) });
  }

  kind.onchange = () => { filters.kind = kind.value; load().catch((e) => showError(e.message)); };
  st.onchange = () => { filters.state = st.value; load().catch((e) => showError(e.message)); };
  label.onchange = () => { filters.label = label.value.trim(); load().catch((e) => showError(e.message)); };
  await load();
  every(2000, () => { if (studies.some((s) => /RUNNING|QUEUED/.test(s.state))) load().catch((e) => showError(e.message)); });
}

// ---- one study ----------------------------------------------------------------------------

function card(label, value, attrs = {}) {
  return el("div", Object.assign({ class: "card" }, attrs), el("div", { class: "label" }, label), el("div", { class: "value" }, value));
}

/** The tuned result's parts that the page shows, whatever the study's kind. */
function resultParts(response) {
  const none = { objective: null, activeBounds: [], candidates: [], params: null };
  if (!response) return none;
  const type = String(response["@type"] || "").split(".").pop();
  if (type === "TuneFormationResponse" || type === "TuneGaitResponse") {
    return { objective: response.objective, activeBounds: response.activeBounds || [], candidates: response.candidates || [], params: response.params };
  }
  if (type === "TuneMissionResponse") {
    const f = response.formation || {}, g = response.gait || {};
    return { objective: f.objective, activeBounds: [...(g.activeBounds || []), ...(f.activeBounds || [])], candidates: [], params: Object.assign({}, g.params, f.params) };
  }
  return none;
}

async function studyView(view, id) {
  const path = `/api/v1/studies/${encodeURIComponent(id)}`;
  let study = await api(path);
  let operation = await api(`${path}/operation`);
  const history = { last: 0, ids: [], objective: [], phase: [], params: [], paramNames: [], phases: [] };

  const title = el("h1", {}, study.displayName || id);
  const cards = el("div", { class: "cards" });
  const labels = el("p", { class: "labels" }, Object.entries(study.labels || {}).map(([k, v]) => el("span", {}, `${k}=${v}`)));
  const actions = el("p", { class: "actions" });
  const charts = el("div", { class: "grid" });
  const convergence = el("div", { class: "chart", id: "chart-convergence" });
  const parallel = el("div", { class: "chart", id: "chart-parallel" });
  charts.append(convergence, parallel);
  const details = el("div", { id: "details" });
  const swarm = el("div", { id: "swarm" });
  view.append(title, labels, cards, actions, charts, details, swarm);

  if (state.info.changesAllowed) {
    actions.append(
      el("button", { onclick: async () => { await api(`${path}/cancel`, { method: "POST" }).catch((e) => showError(e.message)); } }, "Cancel"),
      el("button", { onclick: async () => {
        if (!confirm("Delete this study and its trials?")) return;
        await api(path, { method: "DELETE" }).then(() => { location.hash = "#/"; }).catch((e) => showError(e.message));
      } }, "Delete"));
  }
  const other = el("input", { id: "compare-with", placeholder: "compare with study id" });
  actions.append(other, el("button", { onclick: () => { if (other.value.trim()) location.hash = `#/compare/${encodeURIComponent(id)}/${encodeURIComponent(other.value.trim())}`; } }, "Compare"));

  const convChart = chart(convergence, {
    title: { text: "Convergence", left: 8, textStyle: { fontSize: 13 } },
    tooltip: { trigger: "axis" },
    legend: { top: 4, right: 8, type: "scroll", width: "60%" },
    grid: { left: 60, right: 20, top: 40, bottom: 40 },
    xAxis: { type: "value", name: "evaluation", nameLocation: "middle", nameGap: 25 },
    yAxis: { type: "log", scale: true },
    series: [],
  });
  const parChart = chart(parallel, { title: { text: "Parameters (coloured by objective)", left: 8, textStyle: { fontSize: 13 } } });

  function drawCards() {
    const meta = operation.metadata || {};
    const done = num(meta.evaluationsDone ?? study.evaluations), budget = num(meta.evaluationsBudget);
    cards.replaceChildren(
      card("Kind", short(study.kind, "STUDY_KIND_")),
      card("State", short(study.state, "STUDY_STATE_"), { id: "study-state", dataset: { value: study.state } }),
      card("Best objective", fmt(study.bestObjective), { id: "best-objective", dataset: { value: study.bestObjective ?? "" } }),
      card("Evaluations", budget > 0 ? `${done} / ${budget}` : String(done), { id: "progress", dataset: { done: String(done), budget: String(budget) } }),
      card("Stage", study.stage || "–"),
      card("Seed", study.seed),
      card("Resumed", study.resumed),
      card("Created", `${age(study.createTime)} ago`));
    if (study.error && study.error.message) showError(`${short(study.state, "STUDY_STATE_")}: ${study.error.message}`);
  }

  function drawHistory() {
    // One "current" series per phase (search start, reference, gait phase), and the best so far.
    const byPhase = history.phases.map(() => []);
    const best = [];
    let running = Infinity;
    history.ids.forEach((evaluation, i) => {
      const o = history.objective[i];
      if (o !== null && o > 0) byPhase[history.phase[i]].push([evaluation, o]);
      if (o !== null && o < running) { running = o; best.push([evaluation, o]); }
    });
    if (best.length) best.push([history.ids[history.ids.length - 1], running]);
    const series = history.phases.map((phase, p) => ({ name: phase, type: "scatter", symbolSize: 3, large: true, data: byPhase[p] }));
    series.push({ name: "best so far", type: "line", step: "end", showSymbol: false, lineStyle: { width: 2 }, data: best });
    convChart.setOption({ series }, { replaceMerge: ["series"] });
    convergence.dataset.points = String(history.ids.length);

    const names = history.paramNames;
    if (!names.length) return;
    const finite = history.objective.filter((o) => o !== null);
    const rows = history.ids.map((_, i) => [...names.map((_, k) => history.params[k][i]), history.objective[i]])
      .filter((row) => row[row.length - 1] !== null);
    parChart.setOption({
      parallelAxis: [...names.map((name, k) => ({ dim: k, name })), { dim: names.length, name: "objective", type: "log" }],
      parallel: { left: 60, right: 60, top: 60, bottom: 30 },
      visualMap: { type: "continuous", dimension: names.length, min: Math.min(...finite), max: Math.max(...finite),
        inRange: { color: ["#1a9850", "#fee08b", "#d73027"] }, orient: "horizontal", right: 8, top: 4, itemHeight: 120, calculable: true },
      series: [{ type: "parallel", lineStyle: { width: 1, opacity: 0.35 }, data: rows, progressive: 2000 }],
    }, { replaceMerge: ["series", "parallelAxis"] });
    parallel.dataset.lines = String(rows.length);
  }

  async function pull() {
    // 2000 points: the charts look the same and a 10⁵-trial study still loads quickly.
    const h = await api(`${path}/history?after=${history.last}&max_points=2000`);
    const phaseMap = h.phases.map((p) => {
      let i = history.phases.indexOf(p);
      if (i < 0) { history.phases.push(p); i = history.phases.length - 1; }
      return i;
    });
    h.paramNames.forEach((name) => {
      if (!history.paramNames.includes(name)) { history.paramNames.push(name); history.params.push(history.ids.map(() => null)); }
    });
    h.trials.id.forEach((trialId, i) => {
      history.ids.push(trialId);
      history.objective.push(h.trials.objective[i]);
      history.phase.push(phaseMap[h.trials.phase[i]]);
      history.paramNames.forEach((name, k) => {
        const j = h.paramNames.indexOf(name);
        history.params[k].push(j < 0 ? null : h.trials.params[j][i]);
      });
    });
    history.last = h.last;
    if (h.reduced) convergence.dataset.reduced = "true";
    drawHistory();
  }

  drawCards();
  await pull();
  await drawDetails(details, operation);
  const finished = () => /SUCCEEDED|FAILED|CANCELLED/.test(study.state);
  if (/SUCCEEDED/.test(study.state)) await drawSwarm(swarm, path);
  markReady("study", { study: id });
  if (!finished()) {
    every(1000, async () => {
      try {
        [study, operation] = await Promise.all([api(path), api(`${path}/operation`)]);
        drawCards();
        await pull();
        if (finished()) {
          state.timers.forEach(clearInterval);
          await drawDetails(details, operation);
          if (/SUCCEEDED/.test(study.state)) await drawSwarm(swarm, path);
        }
      } catch (e) { showError(e.message); }
    });
  }
}

async function drawDetails(container, operation) {
  container.replaceChildren();
  const parts = resultParts(operation.response);
  if (parts.params) {
    container.append(el("h2", {}, "Tuned parameters"), el("table", { id: "tuned-params" },
      el("tbody", {}, Object.entries(parts.params).filter(([k]) => k !== "@type").map(([k, v]) =>
        el("tr", {}, el("td", {}, k), el("td", { class: "num", dataset: { value: v } }, typeof v === "object" ? JSON.stringify(v) : fmt(v)))))));
  }
  if (parts.objective && (parts.objective.terms || []).length) {
    const terms = parts.objective.terms;
    const box = el("div", { class: "chart", id: "chart-terms" });
    container.append(el("h2", {}, "The winner's objective, term by term"), box);
    chart(box, {
      tooltip: { trigger: "axis" }, grid: { left: 150, right: 30, top: 20, bottom: 30 },
      xAxis: { type: "value" }, yAxis: { type: "category", data: terms.map((t) => t.name) },
      series: [{ type: "bar", name: "weighted", data: terms.map((t) => num(t.weighted)) }],
    });
  }
  if (parts.activeBounds.length) {
    container.append(el("h2", {}, "Active bounds"), el("ul", { id: "active-bounds" }, parts.activeBounds.map((b) =>
      el("li", { class: "bound" }, `${b.variable} at its ${short(b.side, "BOUND_SIDE_")} bound ${fmt(b.value)} (unconstrained optimum ${fmt(b.optimum)})`))));
  }
  if (parts.candidates.length) drawSweep(container, parts.candidates);
}

function topologyName(t) {
  if (!t) return "–";
  if (t.preset) return `${short(t.preset.preset, "TOPOLOGY_PRESET_")} of ${t.preset.followers}`;
  if (t.edges) return `edges(${(t.edges.edges || []).length})`;
  return "–";
}

function drawSweep(container, candidates) {
  const topologies = [...new Set(candidates.map((c) => topologyName(c.topology)))];
  const controllers = [...new Set(candidates.map((c) => short(c.controller, "CONTROLLER_KIND_")))];
  const cells = candidates.map((c) => [topologies.indexOf(topologyName(c.topology)), controllers.indexOf(short(c.controller, "CONTROLLER_KIND_")), num(c.objective && c.objective.total)]);
  const finite = cells.map((c) => c[2]).filter(Number.isFinite);
  const box = el("div", { class: "chart", id: "chart-sweep" });
  container.append(el("h2", {}, "Sweep: topology × controller"), box, el("table", { id: "candidates" },
    el("thead", {}, el("tr", {}, ["Rank", "Candidate", "Topology", "Controller", "Objective", "Evaluations"].map((h) => el("th", {}, h)))),
    el("tbody", {}, candidates.map((c) => el("tr", {},
      el("td", { class: "num" }, c.rank), el("td", {}, c.name), el("td", {}, topologyName(c.topology)),
      el("td", {}, short(c.controller, "CONTROLLER_KIND_")), el("td", { class: "num" }, fmt(c.objective && c.objective.total)),
      el("td", { class: "num" }, c.evaluations))))));
  chart(box, {
    tooltip: {}, grid: { left: 100, right: 80, top: 20, bottom: 40 },
    xAxis: { type: "category", data: topologies }, yAxis: { type: "category", data: controllers },
    visualMap: { min: Math.min(...finite), max: Math.max(...finite), calculable: true, right: 0, top: "center", inRange: { color: ["#1a9850", "#fee08b", "#d73027"] } },
    series: [{ type: "heatmap", data: cells, label: { show: true, formatter: (p) => fmt(p.value[2], 4) } }],
  });
}

async function drawSwarm(container, path) {
  let view;
  try { view = await api(`${path}/swarm`); } catch (e) {
    container.replaceChildren(el("p", { class: "note" }, `No swarm view: ${e.message}`));
    return;
  }
  container.replaceChildren();
  if (view.kind === "swarm") drawFormation(container, view);
  else drawWalk(container, view);
}

function drawFormation(container, v) {
  const xyBox = el("div", { class: "chart tall", id: "chart-xy", dataset: { followers: String(v.followers.length), samples: String(v.samples) } });
  const errBox = el("div", { class: "chart", id: "chart-error" });
  const speedBox = el("div", { class: "chart", id: "chart-speed" });
  const slider = el("input", { type: "range", min: 0, max: v.times.length - 1, value: v.times.length - 1, id: "scrubber" });
  const clock = el("span", {}, "");
  container.append(el("h2", {}, "The winner's swarm (re-simulated)"),
    el("p", { class: "note" }, `RMS error ${fmt(v.metrics.rmsErrorM)} m, max ${fmt(v.metrics.maxErrorM)} m, min separation ${fmt(v.metrics.minSeparationM)} m over ${v.samples} steps`),
    el("div", { class: "scrubber" }, "time", slider, clock), xyBox, el("div", { class: "grid" }, errBox, speedBox));
  const pts = (p) => p.x.map((x, i) => [x, p.y[i]]);
  const series = [{ name: "leader", type: "line", showSymbol: false, lineStyle: { width: 2, color: "#111" }, data: pts(v.leader) }];
  v.followers.forEach((f) => {
    series.push({ name: `anchor ${f.follower}`, type: "line", showSymbol: false, lineStyle: { type: "dashed", width: 1 }, data: pts(f.anchor) });
    series.push({ name: `follower ${f.follower}`, type: "line", showSymbol: false, data: pts(f.position) });
  });
  series.push({ name: "now", type: "scatter", symbolSize: 10, data: [] });
  const xy = chart(xyBox, {
    tooltip: {}, legend: { type: "scroll", top: 4 }, grid: { left: 60, right: 20, top: 40, bottom: 40 },
    xAxis: { type: "value", name: "x (m)", scale: true }, yAxis: { type: "value", name: "y (m)", scale: true }, series,
  });
  const over = (key, name) => ({
    tooltip: { trigger: "axis" }, legend: { type: "scroll", top: 4 }, grid: { left: 60, right: 20, top: 40, bottom: 40 },
    xAxis: { type: "value", name: "t (s)", nameLocation: "middle", nameGap: 25 }, yAxis: { type: "value", name },
    series: v.followers.map((f) => ({ name: `follower ${f.follower}`, type: "line", showSymbol: false, data: f[key].map((e, i) => [v.times[i], e]) })),
  });
  chart(errBox, over("error", "error to anchor (m)"));
  chart(speedBox, over("speed", "speed (m/s)"));
  const scrub = () => {
    const i = Number(slider.value);
    clock.textContent = `${fmt(v.times[i], 4)} s`;
    const now = [[v.leader.x[i], v.leader.y[i]], ...v.followers.map((f) => [f.position.x[i], f.position.y[i]])];
    xy.setOption({ series: [...series.slice(0, -1).map(() => ({})), { data: now }] });
  };
  slider.addEventListener("input", scrub);
  scrub();
}

function drawWalk(container, v) {
  const bodyBox = el("div", { class: "chart tall", id: "chart-walk", dataset: { samples: String(v.samples) } });
  const feetBox = el("div", { class: "chart", id: "chart-feet" });
  const heading = num(v.commanded && v.commanded.headingRad) || 0;
  const distance = num(v.commanded && v.commanded.distanceM) || num(v.metrics.distanceM) || 1;
  const x0 = v.body.x[0] || 0, y0 = v.body.y[0] || 0;
  container.append(el("h2", {}, "The winner's walk (re-simulated)"),
    el("p", { class: "note" }, `mean cross-track ${fmt(v.metrics.meanCrosstrackM)} m, max ${fmt(v.metrics.maxCrosstrackM)} m, step ${fmt(v.metrics.stepLengthM)} m`),
    bodyBox, feetBox);
  const pts = (p) => p.x.map((x, i) => [x, p.y[i]]);
  chart(bodyBox, {
    tooltip: {}, legend: { top: 4 }, grid: { left: 60, right: 20, top: 40, bottom: 40 },
    xAxis: { type: "value", name: "x (m)", scale: true }, yAxis: { type: "value", name: "y (m)", scale: true },
    series: [
      { name: "commanded", type: "line", showSymbol: false, lineStyle: { type: "dashed", color: "#111" },
        data: [[x0, y0], [x0 + distance * Math.cos(heading), y0 + distance * Math.sin(heading)]] },
      { name: "body", type: "line", showSymbol: false, lineStyle: { width: 2 }, data: pts(v.body) },
      ...v.feet.map((f) => ({ name: `foot ${f.leg}`, type: "line", showSymbol: false, lineStyle: { width: 1, opacity: 0.6 }, data: pts(f) })),
    ],
  });
  chart(feetBox, {
    tooltip: { trigger: "axis" }, legend: { top: 4 }, grid: { left: 60, right: 20, top: 40, bottom: 40 },
    xAxis: { type: "value", name: "t (s)", nameLocation: "middle", nameGap: 25 }, yAxis: { type: "value", name: "foot height (m)" },
    series: v.feet.map((f) => ({ name: `foot ${f.leg}`, type: "line", showSymbol: false, data: f.z.map((z, i) => [v.times[i], z]) })),
  });
}

// ---- comparing two studies ----------------------------------------------------------------

async function compareView(view, a, b) {
  const c = await api(`/api/v1/compare?a=${encodeURIComponent(a)}&b=${encodeURIComponent(b)}`);
  const name = (s) => (s.study && (s.study.displayName || studyId(s.study.name))) || "–";
  const box = el("div", { class: "chart", id: "chart-compare" });
  view.append(el("h1", {}, "Comparison"),
    el("table", { id: "compare" },
      el("thead", {}, el("tr", {}, el("th", {}, ""), el("th", {}, "A"), el("th", {}, "B"))),
      el("tbody", {},
        el("tr", {}, el("td", {}, "study"), el("td", {}, el("a", { href: `#/study/${encodeURIComponent(a)}` }, name(c.a))), el("td", {}, el("a", { href: `#/study/${encodeURIComponent(b)}` }, name(c.b)))),
        el("tr", {}, el("td", {}, "kind"), el("td", {}, short(c.a.study.kind, "STUDY_KIND_")), el("td", {}, short(c.b.study.kind, "STUDY_KIND_"))),
        el("tr", {}, el("td", {}, "best objective"), el("td", { class: "num", dataset: { value: c.a.study.bestObjective ?? "" } }, fmt(c.a.study.bestObjective)), el("td", { class: "num", dataset: { value: c.b.study.bestObjective ?? "" } }, fmt(c.b.study.bestObjective))),
        el("tr", {}, el("td", {}, "evaluations"), el("td", { class: "num" }, c.a.study.evaluations), el("td", { class: "num" }, c.b.study.evaluations)),
        (c.params || []).map((p) => el("tr", {}, el("td", {}, p.name), el("td", { class: "num" }, fmt(p.a)), el("td", { class: "num" }, fmt(p.b)))))),
    el("p", { id: "better" }, `Better: ${c.better || "–"}; best objective B − A = ${fmt(c.bestObjectiveDelta)}`),
    el("h2", {}, "Convergence"), box);
  const curve = (s) => (s.convergence || []).map((p) => [num(p.evaluation), num(p.bestObjective)]);
  chart(box, {
    tooltip: { trigger: "axis" }, legend: { top: 4 }, grid: { left: 60, right: 20, top: 40, bottom: 40 },
    xAxis: { type: "value", name: "evaluation", nameLocation: "middle", nameGap: 25 }, yAxis: { type: "log", name: "best objective" },
    series: [{ name: "A", type: "line", step: "end", data: curve(c.a) }, { name: "B", type: "line", step: "end", data: curve(c.b) }],
  });
  markReady("compare");
}
