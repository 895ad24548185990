// The studio page: submit a transfer, watch it (progress, energies), compare in 3D, download.
// Plain ES modules, no build step: the service serves these files as they are.
import * as api from './api.js';
import { drawEnergyChart } from './chart.js';

const $ = (id) => document.getElementById(id);
const FILE_FIELDS = ['source_rest', 'source_pose', 'target_rest', 'segmentation'];
const ENERGY_REFRESH_MS = 700;  // at most this often while a job runs: the curves file is rewritten as it goes

const state = { examples: [], job: null, stopFollow: null, curves: null, energyAt: 0, energyTimer: null,
                viewer: null, viewerReady: null, view: null, snapshots: null, contacts: null, before: null };

// ---------------------------------------------------------------- submit
function selectedSource() {
  return document.querySelector('input[name="source"]:checked').value;
}

function showSource() {
  const files = selectedSource() === 'files';
  $('file-inputs').hidden = !files;
  $('example-inputs').hidden = files;
}

async function loadExamples() {
  try {
    state.examples = (await api.listExamples()).examples;
  } catch (err) {
    showFieldError({ field: 'example', reason: `cannot list examples: ${err.message}` });
    return;
  }
  $('example').replaceChildren(...state.examples.map((e) => new Option(e.name, e.name)));
  const preferred = state.examples.find((e) => e.name === 'hands_on_hips_thin_to_big');
  if (preferred) $('example').value = preferred.name;
  describeExample();
}

function describeExample() {
  const e = state.examples.find((x) => x.name === $('example').value);
  $('example-description').textContent = e ? `${e.description} (up ${e.up ?? 'y'}, ground ${e.ground ?? 'auto'})` : '';
}

// Only the options the user set: the others keep the preset's (and the example's up/ground) values.
function options() {
  const out = { preset: $('preset').value };
  if ($('up').value) out.up = $('up').value;
  const ground = $('ground').value.trim();
  if (ground) out.ground = ground;
  if ($('contact_threshold_ratio').value) out.contact_threshold_ratio = Number($('contact_threshold_ratio').value);
  if ($('max_iterations').value) out.max_iterations = Number($('max_iterations').value);
  const every = Number($('snapshot_every').value);
  if (every >= 1) {
    // up to the options' iteration cap: the solver keeps only the iterations it reaches
    const last = out.max_iterations || 5000;
    out.snapshot_iterations = Array.from({ length: Math.floor(last / every) + 1 }, (_, k) => k * every);
    if (out.snapshot_iterations.at(-1) !== last) out.snapshot_iterations.push(last);
  }
  return out;
}

function clearErrors() {
  document.querySelectorAll('.field-error').forEach((el) => { el.textContent = ''; });
  document.querySelectorAll('[aria-invalid]').forEach((el) => el.removeAttribute('aria-invalid'));
}

// detail: the API's {code, field, file, reason}. "options.max_iterations" shows under the max_iterations input,
// a file field under its file input; anything else under the submit button.
function showFieldError(detail) {
  const name = (detail.field || '').replace(/^options\./, '').split('.')[0];
  const slot = $(`err-${name}`) || $('err-form');
  slot.textContent = (detail.file ? `${detail.file}: ` : '') + detail.reason +
                     (slot.id === 'err-form' && detail.field ? ` (${detail.field})` : '');
  const input = $(name);
  if (input && slot.id !== 'err-form') {
    input.setAttribute('aria-invalid', 'true');
    if (name === 'example' || FILE_FIELDS.includes(name)) {
      document.querySelector(`input[name="source"][value="${name === 'example' ? 'example' : 'files'}"]`).checked = true;
      showSource();
    }
    input.focus();
  }
}

async function submit(event) {
  event.preventDefault();
  clearErrors();
  const form = new FormData();
  if (selectedSource() === 'example') {
    form.append('example', $('example').value);
  } else {
    for (const field of FILE_FIELDS) {
      const file = $(field).files[0];
      if (!file) { showFieldError({ field, reason: 'choose or drop a file' }); return; }
      form.append(field, file, file.name);
    }
  }
  form.append('options', JSON.stringify(options()));
  $('submit-button').disabled = true;
  try {
    const status = await api.submitJob(form);
    location.hash = `job=${status.id}`;  // hashchange opens it
    refreshJobs();
  } catch (err) {
    showFieldError(err instanceof api.ApiError ? err.detail : { reason: err.message });
  } finally {
    $('submit-button').disabled = false;
  }
}

// Drop a file on a box: same as choosing it with the picker.
function setupDrops() {
  document.querySelectorAll('.drop').forEach((zone) => {
    const input = zone.querySelector('input[type=file]');
    zone.addEventListener('dragover', (e) => { e.preventDefault(); zone.classList.add('over'); });
    zone.addEventListener('dragleave', () => zone.classList.remove('over'));
    zone.addEventListener('drop', (e) => {
      e.preventDefault();
      zone.classList.remove('over');
      if (e.dataTransfer.files.length) input.files = e.dataTransfer.files;
    });
  });
}

// ---------------------------------------------------------------- job list
function age(iso) {
  const s = Math.max(0, (Date.now() - new Date(iso).getTime()) / 1000);
  if (s < 60) return `${Math.round(s)} s`;
  if (s < 3600) return `${Math.round(s / 60)} min`;
  if (s < 86400) return `${Math.round(s / 3600)} h`;
  return `${Math.round(s / 86400)} d`;
}

async function refreshJobs() {
  let list;
  try { list = await api.listJobs(); } catch { return; }
  $('job-rows').replaceChildren(...list.jobs.map((job) => {
    const row = document.createElement('tr');
    if (state.job?.id === job.id) row.classList.add('current');
    const link = Object.assign(document.createElement('a'), { href: `#job=${job.id}`,
                                                              textContent: job.example || job.id.slice(-10) });
    link.title = job.id;
    const pct = job.progress ? `${Math.round(job.progress.fraction * 100)} %` : '';
    const cells = [link, badge(job.status), pct, age(job.created_at)];
    row.replaceChildren(...cells.map((c) => {
      const td = document.createElement('td');
      td.append(c);
      return td;
    }));
    return row;
  }));
}

function badge(status) {
  return Object.assign(document.createElement('span'), { className: `badge ${status}`, textContent: status });
}

// ---------------------------------------------------------------- job view
function jobFromHash() {
  const m = location.hash.match(/job=([\w-]+)/);
  return m ? m[1] : null;
}

async function openJob(id) {
  state.stopFollow?.();
  clearTimeout(state.energyTimer);
  // view: this opening's viewer loads (inputs, result), each started once; a later openJob makes a new one
  // and the loads of the old one drop what they fetch.
  Object.assign(state, { job: null, curves: null, snapshots: null, energyAt: 0, energyTimer: null, view: {},
                         contacts: null, before: null });
  $('viewer').dataset.loaded = '';
  $('viewer').dataset.job = id || '';
  if (!id) return;
  const opening = state.view;
  let status;
  try { status = await api.getJob(id); } catch (err) {
    if (state.view !== opening) return;
    $('job-title').textContent = `Job ${id}`;
    $('job-placeholder').hidden = false;
    $('job-placeholder').textContent = err.message;
    $('job-body').hidden = true;
    return;
  }
  if (state.view !== opening) return;  // another job was opened meanwhile
  $('job-placeholder').hidden = true;
  $('job-body').hidden = false;
  $('job-title').textContent = `Job ${status.example ? `${status.example} · ` : ''}${id}`;
  $('job-error').textContent = '';
  $('quality').replaceChildren();
  $('snapshot-row').hidden = true;
  $('highlight-toggle').disabled = true;
  $('highlight-summary').textContent = '';
  $('result-label').textContent = 'Result';
  $('copy-status').textContent = '';
  $('contacts-box').hidden = true;
  $('resolve-error').textContent = '';
  showFromJob(status);
  setDownloads(null);
  drawEnergyChart($('energy-chart'), null);
  renderStatus(status);
  refreshJobs();
  loadViewer(status, false);
  if (status.status !== 'finished') loadContacts(status);  // finished() loads the measured ones
  if (api.TERMINAL.has(status.status)) { finished(status); return; }
  state.stopFollow = api.followJob(id, {
    onStatus: renderStatus,
    onProgress: (p) => {
      if (state.job?.id !== id) return;
      state.job.progress = p;
      renderProgress(p, state.job.status);
      scheduleEnergy();
    },
    onDone: (s) => { refreshJobs(); finished(s); },
  });
}

function renderStatus(status) {
  // a cancelled or failed job's status has no progress: keep the last one seen, to say where it stopped
  const last = state.job?.id === status.id ? state.job.progress : null;
  state.job = { ...(state.job || {}), ...status };
  if (!status.progress && last && api.TERMINAL.has(status.status) && status.status !== 'finished') {
    status = { ...status, progress: last };
    state.job.progress = last;
  }
  $('job-status').replaceWith(Object.assign(badge(status.status), { id: 'job-status' }));
  $('job-detail').textContent = queueText(status);
  const terminal = api.TERMINAL.has(status.status);
  $('cancel-button').hidden = terminal;
  $('cancel-button').disabled = !!status.cancel_requested;
  if (status.error) $('job-error').textContent = status.error;
  if (status.progress) renderProgress(status.progress, status.status);
  else {
    $('progress').value = 0;
    $('progress-text').textContent = {
      queued: 'Queued: waiting for a worker.', running: 'Starting…',
      retrying: `Retrying: attempt ${status.attempts} of ${status.max_attempts ?? '?'} lost its worker; the next waits for one.`,
      cancelled: status.started_at ? 'Cancelled while running.' : 'Cancelled before it started.',
      failed: status.started_at ? 'Failed while running.' : 'Failed before it started.',
      finished: 'Finished.' }[status.status] || '';
  }
  if (status.cancel_requested && !terminal) $('progress-text').textContent = 'Cancelling: the job stops at its next progress report…';
  if (terminal && status.status !== 'finished') $('viewer-message').textContent = viewerHint();
  $('resolve-button').disabled = status.status !== 'finished';
}

// queue_position counts the queued jobs ahead (0: next); a worker may still be busy with a running one.
function queueText(status) {
  if (status.status === 'queued') {
    const n = status.queue_position;
    if (n == null) return '';
    return n === 0 ? 'next in the queue, waiting for a free worker' : `${n} job${n > 1 ? 's' : ''} ahead in the queue`;
  }
  return status.worker ? `worker ${status.worker}` : '';
}

// What the result view says while it has no result.
function viewerHint() {
  return { cancelled: 'Cancelled: there is no result.', failed: 'Failed: there is no result.' }[state.job?.status] ??
         'The result appears here when the job has finished.';
}

function seconds(s) {
  if (s == null) return '…';
  return s < 90 ? `${Math.round(s)} s` : `${Math.round(s / 60)} min`;
}

function renderProgress(p, status) {
  $('progress').value = status === 'finished' ? 1 : p.fraction || 0;
  const at = p.iteration ? ` at iteration ${p.iteration} / ${p.max_iterations}` : ' before it started iterating';
  if (status === 'finished') {
    $('progress-text').textContent = `Finished: ${p.iteration} iterations in ${seconds(p.elapsed_s)}.`;
  } else if (status === 'cancelled') {
    $('progress-text').textContent = `Cancelled${at}.`;
  } else if (status === 'failed') {
    $('progress-text').textContent = `Failed${at}.`;
  } else if (state.job?.cancel_requested) {
    $('progress-text').textContent = 'Cancelling: the job stops at its next progress report…';
  } else if (p.phase === 'solving') {
    // eta_s assumes every remaining iteration runs: the solver may converge sooner
    $('progress-text').textContent = `Iteration ${p.iteration} / ${p.max_iterations} · ` +
      `${Math.round((p.fraction || 0) * 100)} % · about ${seconds(p.eta_s)} left at most`;
  } else {
    $('progress-text').textContent = `${p.phase[0].toUpperCase()}${p.phase.slice(1)}…`;
  }
}

// Refetch the curves at most every ENERGY_REFRESH_MS while progress events arrive. The worker writes them with
// each solving progress report (iteration >= 1), just after it: before that /energy answers 409.
function scheduleEnergy() {
  if (state.energyTimer || !hasEnergy()) return;
  if (!state.energyAt) state.energyAt = Date.now() - ENERGY_REFRESH_MS + 250;  // the first: a moment after
  const wait = Math.max(0, state.energyAt + ENERGY_REFRESH_MS - Date.now());
  state.energyTimer = setTimeout(async () => {
    state.energyTimer = null;
    state.energyAt = Date.now();
    await loadEnergy();
  }, wait);
}

function hasEnergy() {
  const j = state.job;
  return !!j && j.kind !== 'sequence' && (j.status === 'finished' || (j.progress?.phase === 'solving' && j.progress.iteration >= 1));
}

async function loadEnergy() {
  const id = state.job?.id;
  if (!id || !hasEnergy()) return;
  try {
    const curves = await api.getEnergy(id);
    if (state.job?.id !== id) return;
    state.curves = curves;
    drawChart();
  } catch { /* 409 before the first iteration */ }
}

function drawChart() {
  const drawn = drawEnergyChart($('energy-chart'), state.curves, state.job?.progress?.max_iterations || 0);
  $('energy-chart').dataset.points = drawn ? String(state.curves.iterations.length) : '0';
}

async function finished(status) {
  if (state.job?.id !== status.id) return;
  clearTimeout(state.energyTimer);
  state.energyTimer = null;
  renderStatus(status);
  await loadEnergy();
  if (status.status !== 'finished' || state.job?.id !== status.id) return;
  setDownloads(status);
  renderQuality(status.quality);
  loadContacts(status);
  await loadViewer(status, true);
}

function setDownloads(status) {
  const links = { 'dl-glb': 'result_glb', 'dl-obj': 'result_obj', 'dl-ply': 'result_ply', 'dl-usdc': 'result_usdc' };
  for (const [id, key] of Object.entries(links)) enable($(id), status && status.links[key], `${status?.id}.${id.slice(3)}`);
  enable($('dl-csv'), status && `${status.links.energy}?format=csv`, `${status?.id}-energy.csv`);
  enable($('dl-json'), status && `${status.links.energy}?format=json`, `${status?.id}-energy.json`);
}

function enable(link, href, filename) {
  if (href) { link.href = href; link.download = filename; link.removeAttribute('aria-disabled'); }
  else { link.removeAttribute('href'); link.setAttribute('aria-disabled', 'true'); }
}

// With an API key a plain link cannot authenticate: fetch the file and hand the browser a blob instead.
async function downloadWithKey(event) {
  const link = event.target.closest('a[href]');
  if (!link || !api.apiKey()) return;
  event.preventDefault();
  const url = URL.createObjectURL(await api.fetchBlob(link.getAttribute('href')));
  const a = Object.assign(document.createElement('a'), { href: url, download: link.download });
  a.click();
  setTimeout(() => URL.revokeObjectURL(url), 10000);
}

function renderQuality(q) {
  if (!q) return;
  const pen = q.penetration || {}, c = q.contacts || {}, s = q.shape || {};
  const pct = (f) => (f == null ? '—' : `${Math.round(f * 100)} %`);
  const rows = [
    ['Penetrating vertices', `${pen.non_adjacent?.vertices ?? 0} (non-adjacent parts), ` +
                             `${pen.adjacent_off_seam?.vertices ?? 0} (adjacent, off the seam)`],
    ['Below ground', pen.below_ground ? `${pen.below_ground.vertices} vertices` : 'no ground'],
    ['Contact pairs kept', `${c.pairs_kept ?? 0} / ${c.pairs ?? 0} (${pct(c.pairs_kept_fraction)})`],
    ['Ground contacts kept', `${c.ground_kept ?? 0} / ${c.ground ?? 0} (${pct(c.ground_kept_fraction)})`],
    ['Edge length error', s.edge_error_mean_pct == null ? '—' : `${s.edge_error_mean_pct.toFixed(2)} % mean`],
    ['Volume error', s.volume_error_mean_pct == null ? '—' : `${s.volume_error_mean_pct.toFixed(2)} % mean`],
  ];
  $('quality').replaceChildren(...rows.flatMap(([k, v]) => [
    Object.assign(document.createElement('dt'), { textContent: k }),
    Object.assign(document.createElement('dd'), { textContent: v })]));
}

// ---------------------------------------------------------------- viewer
// One viewer for the page, built once however many loads ask for it at the same time.
function ensureViewer() {
  state.viewerReady ??= (async () => {
    try {
      // loaded on demand: a missing three.js (no `npm ci`) or WebGL leaves the rest of the page working
      const { Viewer, webglAvailable } = await import('./viewer.js');
      if (!webglAvailable()) throw new Error('this browser gives no WebGL');
      state.viewer = new Viewer($('viewer-canvas'), { headers: api.authHeaders() });
      state.viewerClass = Viewer;
    } catch (err) {
      $('viewer-message').textContent = `3D viewer unavailable: ${err.message}`;
      return null;
    }
    return state.viewer;
  })();
  return state.viewerReady;
}

// The inputs once per opened job, then (withResult) the result once, whoever calls first; loads of a job
// no longer open drop what they fetched. dataset.loaded: '' → 'inputs' → 'result' (highlights and snapshots in).
async function loadViewer(status, withResult) {
  const view = state.view;
  const current = () => state.view === view && state.job?.id === status.id;
  const viewer = await ensureViewer();
  if (!viewer || !current()) return;
  const id = status.id;
  const up = status.options?.up || 'y';
  try {
    view.inputs ??= (async () => {
      viewer.clear();
      $('viewer').dataset.loaded = '';
      $('viewer-message').textContent = 'Loading meshes…';
      await viewer.load({ source_pose: status.links.inputs.source_pose, target_rest: status.links.inputs.target_rest },
                        up, current);
      if (current()) $('viewer').dataset.loaded = 'inputs';
    })();
    await view.inputs;
    if (!current()) return;
    if (!withResult) {
      if (!view.result) $('viewer-message').textContent = viewerHint();
      return;
    }
    view.result ??= (async () => {
      if (!(await viewer.load({ result: status.links.result_glb }, up, current))) return;
      $('viewer-message').textContent = '';
      await Promise.all([loadHighlights(id, current), loadSnapshots(id, current)]);
      if (current()) $('viewer').dataset.loaded = 'result';
    })();
    await view.result;
  } catch (err) {
    if (current()) $('viewer-message').textContent = `Could not load the meshes: ${err.message}`;
  }
}

async function loadHighlights(id, current) {
  try {
    const h = await api.getHighlights(id);
    if (!current()) return;
    state.viewer.setHighlights(h);
    $('highlight-toggle').disabled = false;
    $('highlight-summary').textContent = `${h.penetrating.length + h.below_ground.length} penetrating, ` +
      `${h.contacts_kept.length} contact vertices kept, ${h.contacts_lost.length} lost`;
    state.viewer.showHighlights($('highlight-toggle').checked);
  } catch { /* jobs from before highlights existed: the toggle stays off */ }
}

async function loadSnapshots(id, current) {
  const list = await api.getSnapshots(id).catch(() => null);
  if (!current() || !list || list.iterations.length < 2) return;
  state.snapshots = list;
  const slider = $('snapshot-slider');
  slider.max = String(list.iterations.length - 1);
  slider.value = slider.max;
  $('snapshot-row').hidden = false;
  showSnapshotLabel();
}

function showSnapshotLabel() {
  const it = state.snapshots.iterations[Number($('snapshot-slider').value)];
  $('snapshot-value').textContent = `${it} / ${state.snapshots.iterations.at(-1)}`;
  return it;
}

async function scrub() {
  if (!state.snapshots || !state.viewer) return;
  const it = showSnapshotLabel();
  const last = Number($('snapshot-slider').value) === state.snapshots.iterations.length - 1;
  $('result-label').textContent = last ? 'Result' : `Iteration ${it}`;
  await state.viewer.showResultPositions(last ? state.job.links.result_glb : state.snapshots.links[String(it)]);
}

// ---------------------------------------------------------------- shared link
async function copyLink() {
  const url = new URL(`#job=${state.job.id}`, location.href).href;
  try {
    await navigator.clipboard.writeText(url);
    $('copy-status').textContent = 'Link copied.';
  } catch {
    // no clipboard (permission, insecure origin): show the link selected, for Ctrl+C
    $('copy-status').textContent = `Copy this link: ${url}`;
  }
}

// ---------------------------------------------------------------- contacts
function showFromJob(status) {
  const from = $('from-job');
  from.hidden = !status.from_job;
  if (!status.from_job) return;
  const link = $('from-job-link');
  link.href = `#job=${status.from_job}`;
  link.textContent = status.from_job;
}

// The job's contact groups (GET /contacts: as submitted, then measured on the result), and for a re-solve
// the earlier job's, for the Before column.
async function loadContacts(status) {
  if (status.kind === 'sequence') return;
  const id = status.id;
  const [groups, before] = await Promise.all([
    api.getContacts(id, true).catch(() => null),
    status.from_job ? api.getContacts(status.from_job).catch(() => null) : null]);
  if (state.job?.id !== id || !groups) return;
  state.contacts = groups;
  state.before = before;
  renderContacts();
}

function pct(f) {
  return f == null ? '—' : `${Math.round(f * 100)} %`;
}

function renderContacts() {
  const { groups, measured } = state.contacts;
  const before = new Map((state.before?.groups || []).map((g) => [g.id, g]));
  $('contacts-box').hidden = false;
  Object.assign($('contact-rows').dataset, { job: state.contacts.id, measured: String(measured) });
  $('contacts-before-head').hidden = !state.before;
  $('contacts-summary').textContent = groups.length
    ? `${groups.length} group${groups.length > 1 ? 's' : ''}, ${groups.filter((g) => g.held).length} held` +
      (measured ? '' : ' (kept shares once the job has finished)')
    : 'The source pose has no contacts.';
  $('contact-rows').replaceChildren(...groups.map((g) => {
    const row = document.createElement('tr');
    row.dataset.group = g.id;
    const box = Object.assign(document.createElement('input'), { type: 'checkbox', checked: g.held,
                                                                 id: `hold-${g.id}` });
    box.dataset.group = g.id;
    box.setAttribute('aria-label', `hold ${g.parts.join(' and ')} (${g.id})`);
    // several groups of one pair: numbered as their ids are (the largest first)
    const k = Number(g.id.split(':').at(-1));
    const several = groups.filter((o) => o.parts.join() === g.parts.join()).length > 1;
    const name = Object.assign(document.createElement('label'), { htmlFor: box.id,
                                                                  textContent: g.parts.join(' · ') + (several ? ` #${k + 1}` : '') });
    name.title = g.id;
    const cells = [box, name, g.kind, String(g.vertices), pct(g.kept_fraction)];
    if (state.before) {
      const b = before.get(g.id);
      cells.push(b ? `${pct(b.kept_fraction)}${b.held ? '' : ' (dropped)'}` : '—');
    }
    row.replaceChildren(...cells.map((c) => {
      const td = document.createElement('td');
      td.append(c);
      return td;
    }));
    if (!g.held) row.classList.add('dropped');
    box.addEventListener('change', () => row.classList.toggle('dropped', !box.checked));
    const show = () => { state.viewer?.showGroup(g); row.classList.add('shown'); };
    const hide = () => { state.viewer?.showGroup(null); row.classList.remove('shown'); };
    row.addEventListener('mouseenter', show);
    row.addEventListener('mouseleave', hide);
    row.addEventListener('focusin', show);
    row.addEventListener('focusout', hide);
    return row;
  }));
}

// Re-solve the open (finished) job warm with the ticked groups held and the others dropped: `contacts`
// replaces the earlier job's as a whole, so both lists are sent complete.
async function resolve() {
  const id = state.job?.id;
  if (!id || !state.contacts) return;
  const boxes = [...document.querySelectorAll('#contact-rows input[type=checkbox]')];
  const contacts = { drop: boxes.filter((b) => !b.checked).map((b) => b.dataset.group),
                     keep: boxes.filter((b) => b.checked).map((b) => b.dataset.group) };
  const form = new FormData();
  form.append('from_job', id);
  form.append('options', JSON.stringify({ contacts }));
  $('resolve-button').disabled = true;
  $('resolve-error').textContent = '';
  try {
    const status = await api.submitJob(form);
    location.hash = `job=${status.id}`;
    refreshJobs();
  } catch (err) {
    $('resolve-error').textContent = err.message;
    $('resolve-button').disabled = false;
  }
}

// ---------------------------------------------------------------- wiring
function init() {
  $('api-key').value = api.apiKey();
  $('api-key').addEventListener('change', () => { api.setApiKey($('api-key').value.trim()); location.reload(); });
  document.querySelectorAll('input[name="source"]').forEach((r) => r.addEventListener('change', showSource));
  $('example').addEventListener('change', describeExample);
  $('submit-form').addEventListener('submit', submit);
  $('cancel-button').addEventListener('click', async () => {
    const id = state.job?.id;
    try {
      const status = await api.cancelJob(id);
      if (state.job?.id !== id) return;
      renderStatus(status);
      if (api.TERMINAL.has(status.status)) { state.stopFollow?.(); refreshJobs(); finished(status); }
    } catch (err) { $('job-error').textContent = err.message; }
  });
  $('copy-link').addEventListener('click', copyLink);
  $('resolve-button').addEventListener('click', resolve);
  $('highlight-toggle').addEventListener('change', (e) => state.viewer?.showHighlights(e.target.checked));
  $('snapshot-slider').addEventListener('input', scrub);
  $('downloads').addEventListener('click', downloadWithKey);
  window.addEventListener('hashchange', () => openJob(jobFromHash()));
  new ResizeObserver(() => drawChart()).observe($('energy-chart'));
  setupDrops();
  showSource();
  loadExamples();
  refreshJobs();
  setInterval(refreshJobs, 3000);  // statuses, progress and ages of the list
  openJob(jobFromHash());
}

// The page's state, for the browser console and the tests.
window.studio = state;
init();
