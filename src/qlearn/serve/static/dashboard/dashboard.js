// The dashboard of `qlearn serve`: reads the JSON API with a reader key kept in sessionStorage
// (never sent anywhere but this server), draws the arms' table and two uPlot charts, refreshes.
"use strict";
const KEY = "qlearn-serve-key";
const REFRESH_MS = 5000;
const COLOURS = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f",
                 "#bcbd22", "#17becf"];
const charts = {};
let timer = null;
window.dashboard = {rendered: 0, error: null};

function key() { return sessionStorage.getItem(KEY); }

async function api(path) {
  const answer = await fetch(path, {headers: {Authorization: "Bearer " + key()}});
  const body = await answer.json();
  if (!answer.ok) throw new Error(body.error || answer.statusText);
  return body;
}

function fixed(value, digits) { return value === null || value === undefined ? "-" : value.toFixed(digits); }
function percent(value) { return value === null || value === undefined ? "-" : (100 * value).toFixed(1) + "%"; }
function utc(seconds) { return new Date(seconds * 1000).toISOString().replace("T", " ").slice(0, 19); }

function cell(row, text, field) {
  const td = row.insertCell();
  td.textContent = text;
  if (field) td.dataset.field = field;
  return td;
}

function renderArms(shown) {
  const body = document.querySelector("#arms tbody");
  body.replaceChildren();
  for (const arm of shown.arms) {
    const row = body.insertRow();
    row.dataset.arm = arm.arm;
    cell(row, arm.arm, "arm");
    cell(row, String(arm.decisions), "decisions");
    cell(row, String(arm.rewards), "rewards");
    cell(row, fixed(arm.mean, 4), "mean");
    cell(row, arm.ci95 ? `${fixed(arm.ci95[0], 4)} to ${fixed(arm.ci95[1], 4)}` : "-", "ci95");
    cell(row, percent(arm.probability_best), "probability_best");
    cell(row, percent(arm.traffic_share), "traffic_share");
    cell(row, percent(arm.intended_share), "intended_share");
  }
  document.getElementById("title").textContent = `${shown.name} (${shown.status})`;
  document.getElementById("summary").textContent =
    `${shown.config.strategy}, mode ${shown.config.mode}, served by ${shown.serving}: ${shown.decisions} decisions, ` +
    `${shown.rewards_learned} rewards learned; best arm ${shown.best_arm} (P = ${percent(shown.best_probability)}).`;
  const srm = document.getElementById("srm");
  srm.hidden = shown.config.mode !== "ab";
  const p = shown.sample_ratio.p_value;
  srm.className = shown.sample_ratio.mismatch ? "mismatch" : "";
  srm.textContent = "Sample-ratio check: " + (p === null ? "not enough traffic yet." :
    `p = ${p.toPrecision(3)}` + (shown.sample_ratio.mismatch ? ": the served split does not match the intended one."
                                                             : ": the served split matches the intended one."));
}

function chart(id, timeline, series, yLabel) {
  const data = [timeline.time, ...timeline.arms.map(arm => series[arm])];
  const options = {
    width: 520, height: 260,
    scales: {x: {time: true}},
    axes: [{}, {label: yLabel}],
    series: [{}, ...timeline.arms.map((arm, i) => ({label: arm, stroke: COLOURS[i % COLOURS.length], spanGaps: true}))],
  };
  const holder = document.getElementById(id);
  const same = charts[id] && charts[id].series.length === data.length;
  if (same) {
    charts[id].setData(data);
  } else {
    if (charts[id]) charts[id].destroy();
    holder.replaceChildren();
    charts[id] = new uPlot(options, data, holder);
  }
}

function renderTail(timeline) {
  const body = document.querySelector("#tail tbody");
  body.replaceChildren();
  for (const d of timeline.tail) {
    const row = body.insertRow();
    cell(row, utc(d.time));
    cell(row, d.decision_id, "decision_id");
    cell(row, d.arm);
    cell(row, fixed(d.propensity, 4));
    cell(row, d.served_by);
    cell(row, d.reward === null ? "-" : String(d.reward));
  }
}

async function refresh() {
  clearTimeout(timer);
  const status = document.getElementById("status");
  if (!key()) { status.textContent = "Enter a reader key to see the experiments."; return; }
  try {
    const listed = (await api("/v1/experiments")).experiments;
    const nav = document.getElementById("experiments");
    nav.replaceChildren();
    const wanted = decodeURIComponent(location.hash.slice(1)) || (listed[0] && listed[0].name);
    for (const e of listed) {
      const link = document.createElement("a");
      link.href = "#" + encodeURIComponent(e.name);
      link.textContent = `${e.name} (${e.status})`;
      if (e.name === wanted) link.className = "current";
      nav.append(link);
    }
    if (!wanted) { status.textContent = "No experiments yet."; document.getElementById("experiment").hidden = true; }
    else {
      const path = "/v1/experiments/" + encodeURIComponent(wanted);
      const [shown, timeline] = await Promise.all([api(path), api(path + "/timeline")]);
      document.getElementById("experiment").hidden = false;
      renderArms(shown);
      chart("shares", timeline, timeline.served_share, "share");
      chart("means", timeline, timeline.cumulative_mean, "mean reward");
      renderTail(timeline);
      status.textContent = "";
    }
    window.dashboard.rendered += 1;
    window.dashboard.error = null;
  } catch (error) {
    status.textContent = error.message;
    window.dashboard.error = error.message;
  }
  timer = setTimeout(refresh, REFRESH_MS);
}

document.getElementById("key-form").addEventListener("submit", event => {
  event.preventDefault();
  sessionStorage.setItem(KEY, document.getElementById("key").value.trim());
  document.getElementById("key").value = "";
  refresh();
});
document.getElementById("forget").addEventListener("click", () => { sessionStorage.removeItem(KEY); location.reload(); });
window.addEventListener("hashchange", refresh);
refresh();
