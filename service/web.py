"""The web page served at / : the job list (live, by polling the API), a form to submit a path
file, and links to each plan's report. Plain HTML + a little JavaScript, no external resources."""

INDEX_HTML = """<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>stiffplan service</title>
<style>
body{font-family:system-ui,sans-serif;margin:2em;max-width:1100px;color:#222}
table{border-collapse:collapse;width:100%}td,th{border:1px solid #ccc;padding:4px 8px;text-align:left}
th{background:#f3f3f3}progress{width:10em}.failed{color:#b00}.succeeded{color:#060}.cancelled{color:#777}
form{border:1px solid #ccc;padding:1em;margin:1em 0}label{margin-right:1em}#msg{margin-left:1em}
</style></head><body>
<h1>stiffplan planning service</h1>
<form id="submit-form">
  <label>Path file (.csv, .json) <input type="file" id="file" name="file" required></label>
  <label>Spacing [mm] <input type="number" id="spacing" value="1" step="any" min="0.01" style="width:5em"></label>
  <label>Seed <input type="number" id="seed" value="0" min="0" style="width:6em"></label>
  <label>API key <input type="password" id="apikey" autocomplete="off" style="width:10em"></label>
  <button type="submit" id="submit">Plan</button><span id="msg"></span>
</form>
<h2>Jobs</h2>
<table id="jobs"><thead><tr><th>created</th><th>id</th><th>kind</th><th>state</th><th>progress</th><th>stage</th>
<th>result</th><th></th></tr></thead><tbody></tbody></table>
<script>
const keyBox = document.getElementById('apikey');
keyBox.value = sessionStorage.getItem('stiffplan-key') || '';
function headers() { const k = keyBox.value.trim(); return k ? {'X-API-Key': k} : {}; }
const ENT = {'&': '&amp;', '<': '&lt;', '>': '&gt;', '"': '&quot;', "'": '&#39;'};
function esc(s) { return String(s ?? '').replace(/[&<>"']/g, c => ENT[c]); }
async function refresh() {
  try {
    const r = await fetch('v1/plans?limit=50', {headers: headers()});
    if (!r.ok) {
      document.getElementById('msg').textContent = 'job list: ' + ((await r.json()).message || r.status);
      return;
    }
    const jobs = (await r.json()).jobs;
    const rows = jobs.map(j => {
      const link = j.state !== 'succeeded' ? ''
        : j.kind === 'plan' ? `<a class="report" href="v1/plans/${j.id}/report">report</a>`
        : j.kind === 'simulation' ? `<a class="sim" href="v1/simulations/${j.id}/result">validation</a>`
        : `<a class="map" href="v1/stiffness-maps/${j.id}/map.png">map</a>`;
      const res = j.error ? esc(j.error.message)
        : (j.summary ? 'index min ' + Number(j.summary.index_min).toPrecision(6) : '');
      const cancel = (j.state === 'queued' || j.state === 'running')
        ? `<button class="cancel" data-id="${j.id}" data-kind="${j.kind}">cancel</button>` : '';
      return `<tr id="job-${j.id}" data-state="${j.state}"><td>${esc(j.created_at)}</td><td>${esc(j.id)}</td>` +
        `<td>${esc(j.kind)}</td><td class="state ${esc(j.state)}">${esc(j.state)}</td>` +
        `<td><progress max="1" value="${j.progress}"></progress> ${(100 * j.progress).toFixed(0)} %</td>` +
        `<td>${esc(j.stage)}</td><td>${res} ${link}</td><td>${cancel}</td></tr>`;
    });
    document.querySelector('#jobs tbody').innerHTML = rows.join('');
  } catch (e) { /* server restarting: try again */ }
}
document.addEventListener('click', async ev => {
  if (ev.target.matches('a.report, a.sim, a.map')) {  // results need the key: fetched, then shown
    ev.preventDefault();
    const r = await fetch(ev.target.getAttribute('href'), {headers: headers()});
    if (!r.ok) { document.getElementById('msg').textContent = 'error: ' + (await r.json()).message; return; }
    location.href = URL.createObjectURL(await r.blob());
    return;
  }
  if (!ev.target.classList.contains('cancel')) return;
  const base = {plan: 'v1/plans/', simulation: 'v1/simulations/'}[ev.target.dataset.kind] || 'v1/stiffness-maps/';
  await fetch(base + ev.target.dataset.id, {method: 'DELETE', headers: headers()});
  refresh();
});
document.getElementById('submit-form').addEventListener('submit', async ev => {
  ev.preventDefault();
  sessionStorage.setItem('stiffplan-key', keyBox.value.trim());
  const fd = new FormData();
  fd.append('file', document.getElementById('file').files[0]);
  fd.append('options', JSON.stringify({spacing: Number(document.getElementById('spacing').value),
                                       seed: Number(document.getElementById('seed').value)}));
  const msg = document.getElementById('msg');
  const r = await fetch('v1/plans', {method: 'POST', body: fd, headers: headers()});
  const body = await r.json();
  msg.textContent = r.ok ? ('submitted ' + body.id) : ('error: ' + body.message);
  msg.dataset.id = r.ok ? body.id : '';
  refresh();
});
refresh();
setInterval(refresh, 1000);
</script></body></html>
"""
