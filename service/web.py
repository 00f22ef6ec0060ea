"""The web page served at / : the job list (live, by polling the API), a form to submit a path
file, each job's downloads and each plan's report. Plain HTML + a little JavaScript, no external
resources (the favicon is an inline SVG: service.report.FAVICON).

The list is keyed by job id: a job's row is made once and then only its cells whose content
changed are written (an open error stays open, a selection stays). Times are relative ("3 min
ago", the ISO time as the tooltip), ids short (8 characters; the full id as the tooltip, a click
copies it), errors one line that expands on click; queued and running jobs have a progress bar,
finished ones none. Every request carries the API key (kept in sessionStorage, for this tab only),
so downloads and the report are fetched by the script and handed to the browser; a refused
request (401, 404, 409, ...) is shown in the message line with its status.
"""
from service.report import FAVICON

INDEX_HTML = """<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>stiffplan service</title>
""" + FAVICON + """
<style>
body{font-family:system-ui,sans-serif;margin:2em;max-width:1400px;color:#222}
table{border-collapse:collapse;width:100%;table-layout:fixed}td,th{border:1px solid #ccc;padding:4px 8px;
text-align:left;vertical-align:top;overflow:hidden}th{background:#f3f3f3}
.c-created{width:6.5em}.c-id{width:6.5em}.c-kind{width:6em}.c-state{width:6.5em}.c-progress{width:11em}
.c-act{width:4.5em}.c-file{width:9em;white-space:nowrap;text-overflow:ellipsis}
code.jid{cursor:copy}progress{width:7em;vertical-align:middle}
.failed{color:#b00}.succeeded{color:#060}.cancelled{color:#777}
details.err summary{white-space:nowrap;overflow:hidden;text-overflow:ellipsis;cursor:pointer;color:#b00}
details.err div{white-space:pre-wrap;font-size:90%;margin-top:.3em}
.c-links a{margin-right:.6em;display:inline-block;overflow-wrap:anywhere}
form{border:1px solid #ccc;padding:1em;margin:1em 0}label{margin-right:1em}
#msg{min-height:1.4em;margin:.4em 0}#msg.error,#list-msg{color:#b00;font-weight:bold}
#report-view{border:1px solid #ccc;margin:1em 0;padding:.5em}#report-frame{width:100%;height:80vh;border:0}
</style></head><body>
<h1>stiffplan planning service</h1>
<form id="submit-form">
  <label>Path file (.csv, .json) <input type="file" id="file" name="file" required></label>
  <label>Spacing [mm] <input type="number" id="spacing" value="1" step="any" min="0.01" style="width:5em"></label>
  <label>Seed <input type="number" id="seed" value="0" min="0" style="width:6em"></label>
  <label>API key <input type="password" id="apikey" autocomplete="off" style="width:10em"></label>
  <button type="submit" id="submit">Plan</button>
</form>
<p id="msg" role="status" aria-live="polite"></p>
<section id="report-view" hidden><button id="report-close" type="button">close report</button>
<span id="report-title"></span><iframe id="report-frame" title="report"></iframe></section>
<h2>Jobs</h2><p id="list-msg" role="alert"></p>
<table id="jobs"><thead><tr><th class="c-created">created</th><th class="c-id">id</th><th class="c-file">file</th>
<th class="c-kind">kind</th><th class="c-state">state</th><th class="c-progress">progress</th><th>result</th>
<th>downloads</th><th class="c-act"></th></tr></thead><tbody></tbody></table>
<script>
'use strict';
const KEY = 'stiffplan-key';
const keyBox = document.getElementById('apikey');
localStorage.removeItem(KEY);  // an earlier page kept it there: a key is kept for this tab only
keyBox.value = sessionStorage.getItem(KEY) || '';
keyBox.addEventListener('change', () => sessionStorage.setItem(KEY, keyBox.value.trim()));
function headers() { const k = keyBox.value.trim(); return k ? {'X-API-Key': k} : {}; }
const ENT = {'&': '&amp;', '<': '&lt;', '>': '&gt;', '"': '&quot;', "'": '&#39;'};
function esc(s) { return String(s ?? '').replace(/[&<>"']/g, c => ENT[c]); }
const msg = document.getElementById('msg');
function say(text, isError) { msg.textContent = text; msg.className = isError ? 'error' : 'ok'; }
async function refusal(what, r) {  // "what: 401 unauthorized: a valid API key is required ..."
  let m = '';
  try { m = (await r.json()).message || ''; } catch (e) { /* not JSON */ }
  return `${what}: ${r.status} ${r.statusText || ''}${m ? ': ' + m : ''}`.replace(/ +:/, ':');
}
function rel(url) { return String(url).replace(/^\\//, ''); }  // the API's links, relative to this page
const CSS_STATE = /^[a-z]+$/;

function ago(iso, now) {
  const t = Date.parse(iso);
  if (!Number.isFinite(t)) return '—';
  const s = Math.max(0, Math.round((now - t) / 1000));
  if (s < 60) return s + ' s ago';
  if (s < 3600) return Math.floor(s / 60) + ' min ago';
  if (s < 86400) return Math.floor(s / 3600) + ' h ago';
  return new Date(t).toISOString().slice(0, 10);
}
const LIVE = new Set(['queued', 'running']);
function progressHtml(j) {
  if (!LIVE.has(j.state)) return '';  // no bar on a finished job
  return `<progress max="1" value="${Number(j.progress) || 0}"></progress> ` +
    `${(100 * (Number(j.progress) || 0)).toFixed(0)} % <span class="stage">${esc(j.stage)}</span>`;
}
function resultHtml(j) {
  if (j.error) {
    const m = String(j.error.message ?? ''), first = m.split('\\n')[0];
    return `<details class="err"><summary title="click to expand">${esc(j.error.code)}: ${esc(first)}</summary>` +
      `<div>${esc(m)}${j.error.field ? '\\nfield: ' + esc(j.error.field) : ''}</div></details>`;
  }
  const s = j.summary;
  if (!s) return '';
  if (s.index_min !== undefined)
    return `index min ${Number(s.index_min).toPrecision(4)} ${esc(s.index_unit)}; ${Number(s.duration_s).toFixed(1)} s`;
  if (s.passed !== undefined) return s.passed ? 'passed' : 'not passed';
  return '';
}
function linksHtml(j) {
  if (j.state !== 'succeeded') return '';
  const L = j.links || {}, a = (cls, href, text, name) =>
    `<a class="${cls}" href="${esc(rel(href))}" data-name="${esc(name)}">${text}</a>`;
  const short = j.id.slice(0, 8);
  if (j.kind === 'plan') {
    // plots and report are rendered after the job succeeded (render_state): linked once they exist
    const rs = j.render_state, rendered = rs === undefined || rs === null || rs === 'done';
    const base = `v1/plans/${j.id}`;
    return a('csv', L.trajectory || base + '/trajectory', 'CSV', `trajectory-${short}.csv`) +
      a('meta', L.metadata || base + '/metadata', 'metadata', `trajectory-${short}.json`) +
      (rendered ? a('plots', base + '/plots', 'plots', '') + a('report', L.report || base + '/report', 'report', '')
        : rs === 'pending' ? '<span class="rendering">rendering plots…</span>'
        : '<span class="failed">plots failed</span>');
  }
  if (j.kind === 'simulation')
    return a('sim', L.result || `v1/simulations/${j.id}/result`, 'result', `validation-${short}.json`);
  return a('mapjson', L.map || `v1/stiffness-maps/${j.id}/map.json`, 'map.json', `map-${short}.json`) +
    a('map', L.plot || `v1/stiffness-maps/${j.id}/map.png`, 'map.png', `map-${short}.png`);
}
const CELLS = ['created', 'id', 'file', 'kind', 'state', 'progress', 'result', 'links', 'act'];
function cellsOf(j, now) {
  return {
    created: `<span title="${esc(j.created_at)}">${esc(ago(j.created_at, now))}</span>`,
    id: `<code class="jid" title="${esc(j.id)} (click to copy)" data-id="${esc(j.id)}">${esc(j.id.slice(0, 8))}</code>`,
    file: j.file_name ? `<span title="${esc(j.file_name)}">${esc(j.file_name)}</span>` : '—',
    kind: esc(j.kind.replace('_', ' ')), state: esc(j.state), progress: progressHtml(j), result: resultHtml(j),
    links: linksHtml(j),
    act: LIVE.has(j.state)
      ? `<button class="cancel" data-id="${esc(j.id)}" data-kind="${esc(j.kind)}">cancel</button>` : '',
  };
}
const rows = new Map();  // job id -> its <tr>, made once
function rowFor(j) {
  let tr = rows.get(j.id);
  if (!tr) {
    tr = document.createElement('tr');
    tr.id = 'job-' + j.id;
    for (const c of CELLS) { const td = document.createElement('td'); td.className = 'c-' + c; tr.appendChild(td); }
    rows.set(j.id, tr);
  }
  return tr;
}
function update(tr, j, now) {  // write only the cells whose content changed
  const cells = cellsOf(j, now);
  CELLS.forEach((c, k) => {
    const td = tr.children[k];
    if (td.dataset.v !== cells[c]) { td.innerHTML = cells[c]; td.dataset.v = cells[c]; }
  });
  if (tr.dataset.state !== j.state) {
    tr.dataset.state = j.state;
    tr.children[4].className = 'c-state' + (CSS_STATE.test(j.state) ? ' ' + j.state : '');
  }
}
let busy = false;
async function refresh() {
  if (busy) return;
  busy = true;
  const listMsg = document.getElementById('list-msg');
  try {
    const r = await fetch('v1/plans?limit=50', {headers: headers()});
    if (!r.ok) { listMsg.textContent = await refusal('job list', r); return; }
    listMsg.textContent = '';
    const jobs = (await r.json()).jobs, now = Date.now(), tbody = document.querySelector('#jobs tbody');
    const seen = new Set();
    jobs.forEach((j, k) => {
      const tr = rowFor(j);
      seen.add(j.id);
      update(tr, j, now);
      if (tbody.children[k] !== tr) tbody.insertBefore(tr, tbody.children[k] || null);
    });
    for (const [id, tr] of rows) if (!seen.has(id)) { tr.remove(); rows.delete(id); }
  } catch (e) {
    listMsg.textContent = 'job list: the server does not answer (' + e + '); trying again';
  } finally { busy = false; }
}

async function fetchOk(what, url) {  // the response, or null with the refusal shown
  const r = await fetch(url, {headers: headers()});
  if (!r.ok) { say(await refusal(what, r), true); return null; }
  return r;
}
async function download(url, name) {
  const r = await fetchOk('download ' + name, url);
  if (!r) return;
  const a = document.createElement('a');
  a.href = URL.createObjectURL(await r.blob());
  a.download = name;
  document.body.appendChild(a);
  a.click();
  a.remove();
  setTimeout(() => URL.revokeObjectURL(a.href), 60000);
  say('downloaded ' + name, false);
}
async function showPlots(link) {  // the plot list -> one link per PNG, in place of "plots"
  const r = await fetchOk('plots', link.getAttribute('href'));
  if (!r) return;
  const id = link.closest('tr').id.slice(4), short = id.slice(0, 8);
  link.outerHTML = (await r.json()).plots.map(n =>
    `<a class="png" href="v1/plans/${esc(id)}/plots/${esc(n)}.png" data-name="${esc(n)}-${short}.png">` +
    `${esc(n)}.png</a>`).join(' ');
}
const view = document.getElementById('report-view'), frame = document.getElementById('report-frame');
async function showReport(link) {  // the report (fetched with the key) in the page; its links fetched the same way
  const r = await fetchOk('report', link.getAttribute('href'));
  if (!r) return;
  const base = link.getAttribute('href').replace(/report$/, '');
  frame.onload = () => frame.contentDocument.addEventListener('click', ev => {
    const a = ev.target.closest('a[data-artefact]');
    if (!a) return;
    ev.preventDefault();
    const art = a.getAttribute('data-artefact');
    download(base + art, art.replace(/^plots\\//, '').replace(/^(trajectory|metadata)$/, m =>
      m === 'trajectory' ? 'trajectory.csv' : 'trajectory.json'));
  });
  frame.srcdoc = await r.text();
  document.getElementById('report-title').textContent = ' plan ' + link.closest('tr').id.slice(4, 12);
  view.hidden = false;
  view.scrollIntoView();
}
document.getElementById('report-close').addEventListener('click', () => { view.hidden = true; frame.srcdoc = ''; });

document.addEventListener('click', async ev => {
  const t = ev.target;
  if (t.matches('code.jid')) {
    try { await navigator.clipboard.writeText(t.dataset.id); say('copied id ' + t.dataset.id, false); }
    catch (e) { getSelection().selectAllChildren(t); say('id ' + t.dataset.id, false); }
    return;
  }
  if (t.matches('.c-links a')) {
    ev.preventDefault();
    if (t.classList.contains('report')) return showReport(t);
    if (t.classList.contains('plots')) return showPlots(t);
    return download(t.getAttribute('href'), t.dataset.name);
  }
  if (!t.classList.contains('cancel')) return;
  const base = {plan: 'v1/plans/', simulation: 'v1/simulations/'}[t.dataset.kind] || 'v1/stiffness-maps/';
  t.disabled = true;
  const r = await fetch(base + t.dataset.id, {method: 'DELETE', headers: headers()});
  if (r.ok) say(`cancel ${t.dataset.id.slice(0, 8)}: ${(await r.json()).state}`, false);
  else { say(await refusal('cancel ' + t.dataset.id.slice(0, 8), r), true); t.disabled = false; }
  refresh();
});
document.getElementById('submit-form').addEventListener('submit', async ev => {
  ev.preventDefault();
  sessionStorage.setItem(KEY, keyBox.value.trim());
  const fd = new FormData();
  fd.append('file', document.getElementById('file').files[0]);
  fd.append('options', JSON.stringify({spacing: Number(document.getElementById('spacing').value),
                                       seed: Number(document.getElementById('seed').value)}));
  msg.dataset.id = '';
  try {
    const r = await fetch('v1/plans', {method: 'POST', body: fd, headers: headers()});
    if (!r.ok) { say(await refusal('submit', r), true); return; }
    const body = await r.json();
    say('submitted ' + body.id.slice(0, 8), false);
    msg.dataset.id = body.id;
  } catch (e) { say('submit: the server does not answer (' + e + ')', true); }
  refresh();
});
refresh();
setInterval(refresh, 1000);
</script></body></html>
"""
