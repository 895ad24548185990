// The studio page: submit a transfer, watch it (progress, energies), compare in 3D, download.
// Plain ES modules, no build step: the service serves these files as they are.
import * as api from './api.js';
import { drawEnergyChart, drawFrameChart } from './chart.js';

const $ = (id) => document.getElementById(id);
const FILE_FIELDS = ['source_rest', 'source_pose', 'target_rest', 'segmentation'];
// the API keeps at most this many iteration snapshots a job (solver/options.py MAX_SNAPSHOTS)
const MAX_SNAPSHOTS = 32;
// an animation's upload: the frames (zip / npz / GLB morph targets, solver/io/sequences.py) instead of the pose
const FRAME_FILE_FIELDS = ['source_rest', 'source_frames', 'target_rest', 'segmentation'];
// a skinned, animated character (solver/io/skinning.py): its bind pose is the rest, its animation the frames,
// its skin weights the segmentation unless one (or a joint_parts map) is given
const ANIMATED_FILE_FIELDS = ['source_animated', 'target_rest'];
const ANIMATED_OPTIONAL_FIELDS = ['segmentation', 'joint_parts'];
const SEQUENCE_FIELDS = ['fps', 'quality_every'];  // the sequence options the form sets
const ENERGY_REFRESH_MS = 700;  // at most this often while a job runs: the curves file is rewritten as it goes

const state = { examples: [], job: null, stopFollow: null, curves: null, energyAt: 0, energyTimer: null,
                viewer: null, viewerReady: null, view: null, snapshots: null, contacts: null, before: null,
                player: { frame: 0, frames: 0, fps: 30, playing: false, raf: null, started: 0, from: 0 }, jobsOffset: 0,
                deleting: new Map() };  // job id -> the timer of its Delete, until sent

// ---------------------------------------------------------------- submit
function selectedSource() {
  return document.querySelector('input[name="source"]:checked').value;
}

// The uploaded source's motion: 'pose', 'frames' or 'animated'.
function selectedMotion() {
  return document.querySelector('input[name="motion"]:checked').value;
}

// 'sequence' for a bundled animation, an uploaded frames file or an animated character, else 'pose'.
function selectedKind() {
  if (selectedSource() === 'files') return selectedMotion() === 'pose' ? 'pose' : 'sequence';
  return state.examples.find((x) => x.name === $('example').value)?.kind || 'pose';
}

function showSource() {
  const files = selectedSource() === 'files';
  $('file-inputs').hidden = !files;
  $('example-inputs').hidden = files;
  const sequence = selectedKind() === 'sequence';
  const motion = selectedMotion();
  $('rest-drop').hidden = motion === 'animated';
  $('pose-drop').hidden = motion !== 'pose';
  $('frames-drop').hidden = motion !== 'frames';
  $('animated-drop').hidden = motion !== 'animated';
  $('joint-parts-drop').hidden = motion !== 'animated';
  $('segmentation-hint').hidden = motion !== 'animated';
  $('sequence-options').hidden = !sequence;
  $('snapshot-field').hidden = sequence;  // a sequence keeps no iteration snapshots
}

async function loadExamples() {
  try {
    const [poses, sequences] = await Promise.all([api.listExamples('pose'), api.listExamples('sequence')]);
    state.examples = [...poses.examples, ...sequences.examples];
    const group = (label, list) => {
      const g = Object.assign(document.createElement('optgroup'), { label });
      g.append(...list.map((e) => new Option(e.name, e.name)));
      return g;
    };
    $('example').replaceChildren(group('Poses', poses.examples), group('Animations', sequences.examples));
  } catch (err) {
    showFieldError({ field: 'example', reason: `cannot list examples: ${err.message}` });
    return;
  }
  const preferred = state.examples.find((e) => e.name === 'hands_on_hips_thin_to_big');
  if (preferred) $('example').value = preferred.name;
  describeExample();
}

function describeExample() {
  const e = state.examples.find((x) => x.name === $('example').value);
  const animation = e?.kind === 'sequence' ? `${e.frames} frames at ${e.fps} fps, ` : '';
  $('example-description').textContent = e
    ? `${e.description} (${animation}up ${e.up ?? 'y'}, ground ${e.ground ?? 'auto'})` : '';
  showSource();
  showPreview(e);
}

// Before any job: the selected example's preview picture (GET /v1/examples: preview), in the job view.
function showPreview(example) {
  const show = !jobFromHash() && !!example?.preview;
  $('preview').hidden = !show;
  if (!show) return;
  $('preview-img').src = example.preview;
  $('preview-img').alt = `${example.name}: source at rest and posed, target at rest and the naive transfer, ` +
    'front and side, coloured by part';
  $('preview-caption').textContent = `${example.name}: ${example.description}`;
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
  if (every >= 1 && selectedKind() === 'pose') {
    // up to the options' iteration cap (the solver keeps only the iterations it reaches), at most MAX_SNAPSHOTS:
    // the first 31 every `every` iterations, where a solve changes most, and the last
    const last = out.max_iterations || 5000;
    const count = Math.min(Math.floor(last / every) + 1, MAX_SNAPSHOTS - 1);
    out.snapshot_iterations = Array.from({ length: count }, (_, k) => k * every);
    if (out.snapshot_iterations.at(-1) !== last) out.snapshot_iterations.push(last);
  }
  return out;
}

function clearErrors() {
  document.querySelectorAll('.field-error').forEach((el) => { el.textContent = ''; });
  document.querySelectorAll('[aria-invalid]').forEach((el) => el.removeAttribute('aria-invalid'));
}

// The sequence options the user set (none: the sequence's own fps, every frame measured).
function sequenceOptions() {
  const out = {};
  for (const name of SEQUENCE_FIELDS) if ($(name).value) out[name] = Number($(name).value);
  return out;
}

// detail: the API's {code, field, file, reason}. "options.max_iterations" shows under the max_iterations input,
// "sequence.fps" under fps, a file field under its file input; anything else under the submit button.
function showFieldError(detail) {
  const name = (detail.field || '').replace(/^(options|sequence)\./, '').split('.')[0];
  const slot = $(`err-${name}`) || $('err-form');
  slot.textContent = (detail.file ? `${detail.file}: ` : '') + detail.reason +
                     (slot.id === 'err-form' && detail.field ? ` (${detail.field})` : '');
  const input = $(name);
  if (input && slot.id !== 'err-form') {
    input.setAttribute('aria-invalid', 'true');
    const motions = { source_pose: 'pose', source_frames: 'frames', source_animated: 'animated',
                      joint_parts: 'animated' };
    if (name === 'example' || FRAME_FILE_FIELDS.includes(name) || name in motions) {
      document.querySelector(`input[name="source"][value="${name === 'example' ? 'example' : 'files'}"]`).checked = true;
      if (name in motions) $(`motion-${motions[name]}`).checked = true;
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
    const motion = selectedMotion();
    const fields = { pose: FILE_FIELDS, frames: FRAME_FILE_FIELDS, animated: ANIMATED_FILE_FIELDS }[motion];
    for (const field of fields) {
      const file = $(field).files[0];
      if (!file) { showFieldError({ field, reason: 'choose or drop a file' }); return; }
      form.append(field, file, file.name);
    }
    for (const field of motion === 'animated' ? ANIMATED_OPTIONAL_FIELDS : []) {
      const file = $(field).files[0];
      if (file) form.append(field, file, file.name);
    }
  }
  form.append('options', JSON.stringify(options()));
  if (selectedKind() === 'sequence') form.append('sequence', JSON.stringify(sequenceOptions()));
  $('submit-button').disabled = true;
  try {
    const status = await api.submitJob(form);
    location.hash = `job=${status.id}`;  // hashchange opens it
    refreshJobs();
    state.scrollToJob = true;  // once it is open (openJob), on narrow screens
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

const JOBS_PAGE = 10;
const UNDO_MS = 5000;  // a confirmed Delete waits this long, with an Undo, before the page sends it

// What a job is: its example, or the names of the files uploaded (posed source, frames or animated → target).
function jobName(job) {
  if (job.example) return job.example;
  const n = job.uploaded_names || {};
  const source = n.source_frames || n.source_animated || n.source_pose;
  return source && n.target_rest ? `${source} → ${n.target_rest}` : job.id.slice(-10);
}

async function refreshJobs() {
  let list;
  try { list = await api.listJobs(JOBS_PAGE, state.jobsOffset); } catch { return; }
  if (!list.jobs.length && state.jobsOffset > 0) {  // the last page emptied (jobs deleted)
    state.jobsOffset = Math.max(0, state.jobsOffset - JOBS_PAGE);
    refreshJobs();
    return;
  }
  const focused = document.activeElement?.closest?.('#job-rows [data-action]');
  const refocus = focused && `#job-rows [data-action="${focused.dataset.action}"][data-job="${focused.dataset.job}"]`;
  $('job-rows').replaceChildren(...list.jobs.map((job) => {
    const row = document.createElement('tr');
    row.dataset.job = job.id;
    if (state.job?.id === job.id) row.classList.add('current');
    const link = Object.assign(document.createElement('a'), { href: `#job=${job.id}`, textContent: jobName(job) });
    link.title = `${job.id}${job.kind === 'sequence' ? ` · ${job.frames} frames` : ''}`;
    const status = document.createElement('span');
    status.append(badge(job.status));
    if (job.progress && !api.TERMINAL.has(job.status)) status.append(` ${Math.round(job.progress.fraction * 100)} %`);
    const created = new Date(job.created_at);
    const time = Object.assign(document.createElement('time'), {
      dateTime: job.created_at, title: `submitted ${created.toLocaleString()}, ${age(job.created_at)} ago`,
      textContent: created.toLocaleTimeString([], { hour: '2-digit', minute: '2-digit', hour12: false }) });
    const live = !api.TERMINAL.has(job.status);
    const verb = state.deleting.has(job.id) ? 'Undo' : live ? 'Cancel' : 'Delete';
    const action = Object.assign(document.createElement('button'), { type: 'button', className: 'secondary small',
                                                                     textContent: verb });
    Object.assign(action.dataset, { action: verb.toLowerCase(), job: job.id });
    action.setAttribute('aria-label', `${verb === 'Undo' ? 'Undo the deletion of' : verb} job ${jobName(job)} (${job.id})`);
    row.classList.toggle('deleting', state.deleting.has(job.id));
    const cells = [link, job.options?.preset ?? '', status, time, action];
    row.replaceChildren(...cells.map((c) => {
      const td = document.createElement('td');
      td.append(c);
      return td;
    }));
    return row;
  }));
  if (refocus) document.querySelector(refocus)?.focus();
  const first = list.total ? list.offset + 1 : 0;
  $('jobs-range').textContent = `${first}–${list.offset + list.jobs.length} of ${list.total}`;
  $('jobs-newer').disabled = list.offset === 0;
  $('jobs-older').disabled = !list.next;
}

// The list's Cancel (a live job), Delete (a finished, failed or cancelled one: DELETE ?purge=true, asked first,
// then sent UNDO_MS later unless Undo is pressed) and Undo.
async function jobAction(event) {
  const button = event.target.closest('button[data-action]');
  if (!button) return;
  const id = button.dataset.job, name = button.closest('tr').querySelector('a').textContent;
  $('jobs-error').textContent = '';
  if (button.dataset.action === 'delete') {
    if (confirm(`Delete job ${name} (${id}) and all its files? You can undo it for ${UNDO_MS / 1000} s.`)) {
      deleteLater(id, name);
    }
    return;
  }
  if (button.dataset.action === 'undo') { undoDelete(id, name); return; }
  button.disabled = true;
  try {
    const status = await api.cancelJob(id);
    if (state.job?.id === id) renderStatus(status);
  } catch (err) {
    $('jobs-error').textContent = `${id}: ${err.message}`;
  }
  refreshJobs();
}

function deleteLater(id, name) {
  state.deleting.set(id, setTimeout(() => sendDelete(id), UNDO_MS));
  $('jobs-note').textContent = `Job ${name} is deleted in ${UNDO_MS / 1000} s: Undo keeps it.`;
  refreshJobs();
}

function undoDelete(id, name) {
  clearTimeout(state.deleting.get(id));
  state.deleting.delete(id);
  $('jobs-note').textContent = `Job ${name} kept.`;
  refreshJobs();
}

async function sendDelete(id, keepalive = false) {
  state.deleting.delete(id);
  try {
    await api.deleteJob(id, keepalive);
    if (state.job?.id === id) location.hash = '';
    $('jobs-note').textContent = `Job ${id} deleted.`;
  } catch (err) {
    $('jobs-error').textContent = `${id}: ${err.message}`;
  }
  refreshJobs();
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
  stopPlaying();
  Object.assign(state.player, { frame: 0, frames: 0 });
  $('viewer').dataset.loaded = '';
  $('viewer').dataset.job = id || '';
  if (!id) {
    $('job-title').textContent = 'No job selected';
    $('job-placeholder').textContent = 'Submit a transfer or pick one in the job list.';
    $('job-placeholder').hidden = false;
    $('job-body').hidden = true;
    showPreview(state.examples.find((x) => x.name === $('example').value));
    return;
  }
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
  // just submitted, one column (narrow screens): the job view is below the form and the list
  if (state.scrollToJob && matchMedia('(max-width: 1099px)').matches) $('job-view').scrollIntoView({ block: 'start' });
  state.scrollToJob = false;
  $('job-title').textContent = `Job ${jobName(status) === id.slice(-10) ? '' : `${jobName(status)} · `}${id}`;
  $('job-error').textContent = '';
  $('quality').replaceChildren();
  $('snapshot-row').hidden = true;
  $('snapshot-note').hidden = true;
  $('highlight-toggle').disabled = true;
  $('highlight-summary').textContent = '';
  $('result-label').textContent = 'Result';
  $('copy-status').textContent = '';
  $('contacts-box').hidden = true;
  $('resolve-error').textContent = '';
  const sequence = status.kind === 'sequence';
  $('energy-box').hidden = sequence;  // a sequence has one energy per frame, no iterations to chart
  $('timeline').hidden = true;
  $('source-label').textContent = sequence ? 'Source frames' : 'Source pose';
  $('grid-toggle').disabled = true;
  $('texture-toggle').disabled = true;
  $('preview').hidden = true;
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
  if (p.frames != null) { renderFrameProgress(p, status); return; }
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

// A sequence job's progress counts the clip's own frames (each once: not a chunk's warm-up overlap), then the
// finishing parts done (the smoothing, a finish job per chunk, the assembly) while it writes and measures.
function renderFrameProgress(p, status) {
  const at = ` after ${p.frames_done} / ${p.frames} frames`;
  const phase = `${p.phase[0].toUpperCase()}${p.phase.slice(1)}…`;
  const finishing = p.parts ? ` ${Math.round((p.parts_done / p.parts) * 100)} % (${p.parts_done} of ${p.parts} ` +
                              'finishing steps done)' : '';
  $('progress-text').textContent = {
    finished: `Finished: ${state.job?.frames ?? p.frames} frames in ${seconds(p.elapsed_s)}.`,
    cancelled: `Cancelled${at}.`, failed: `Failed${at}.`,
  }[status] ?? (state.job?.cancel_requested ? 'Cancelling: the job stops at its next progress report…'
    : p.phase === 'solving' ? `Frame ${p.frames_done} / ${p.frames} solved · ` +
                              `${Math.round((p.fraction || 0) * 100)} % · about ${seconds(p.eta_s)} left`
      : p.phase === 'measuring' ? `Measuring every frame…${finishing}` : `${phase}${finishing}`);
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
  if (status.kind === 'sequence') renderSequenceQuality(status);
  else renderQuality(status.quality);
  loadContacts(status);
  await loadViewer(status, true);
}

// The result links and the report; the name a download gets is the API's own (Content-Disposition:
// `<example|target>-<id>.<fmt>`, `...-report.json`, so those links carry an empty download attribute); the
// energies are named the same way here. An animation offers GLB and USD (on a skinned target its own skeleton),
// NPZ and a ZIP of PLY frames; a pose GLB, OBJ, PLY and USD.
function setDownloads(status) {
  const sequence = status?.kind === 'sequence';
  const links = { 'dl-glb': 'result_glb', 'dl-obj': 'result_obj', 'dl-ply': 'result_ply', 'dl-npz': 'result_npz',
                  'dl-zip': 'result_zip', 'dl-usdc': 'result_usdc', 'dl-report': 'report' };
  for (const [id, key] of Object.entries(links)) {
    enable($(id), status && status.links[key], '');
    if (['dl-npz', 'dl-zip'].includes(id)) $(id).parentElement.hidden = !sequence;
    if (['dl-obj', 'dl-ply'].includes(id)) $(id).parentElement.hidden = sequence;
  }
  const base = `${status ? downloadBase(status) : 'result'}-${status?.id}-energy`;
  enable($('dl-csv'), status && `${status.links.energy}?format=csv`, `${base}.csv`);
  enable($('dl-json'), status && `${status.links.energy}?format=json`, `${base}.json`);
}

// What the API names a job's downloads by (service.jobs.Jobs.download_name): the example, or the uploaded
// target's name without its extension, in file-name-safe characters.
function downloadBase(status) {
  const name = status.example || (status.uploaded_names?.target_rest || '').replace(/\.[^.]*$/, '');
  return name.replace(/[^A-Za-z0-9_.-]+/g, '_').replace(/^[._]+|[._]+$/g, '').slice(0, 60) || 'result';
}

function enable(link, href, filename) {
  if (href) { link.href = href; link.download = filename; link.removeAttribute('aria-disabled'); }
  else { link.removeAttribute('href'); link.setAttribute('aria-disabled', 'true'); }
}

// With an API key a plain link cannot authenticate: fetch the file and hand the browser a blob instead, named
// as the API names it.
async function downloadWithKey(event) {
  const link = event.target.closest('a[href]');
  if (!link || !api.apiKey()) return;
  event.preventDefault();
  const { blob, filename } = await api.fetchDownload(link.getAttribute('href'));
  const url = URL.createObjectURL(blob);
  const a = Object.assign(document.createElement('a'), { href: url, download: link.download || filename || '' });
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

// A sequence job's report (status.quality: summary over the measured frames, per_frame, temporal).
function renderSequenceQuality(status) {
  const q = status.quality || {}, sum = q.summary || {}, t = q.temporal || {};
  const worst = (name, f = (v) => v) => {
    const m = sum[name];
    return m ? `${f(m.mean)} mean, ${f(m.worst)} worst (frame ${m.worst_frame})` : '—';
  };
  const pctOf = (v) => `${Math.round(v * 100)} %`, one = (v) => v.toFixed(1);
  const rows = [
    ['Frames', `${status.frames} at ${status.fps} fps; measured: ${(q.per_frame || []).length}`],
    ['Penetrating vertices', worst('penetrating_vertices', one)],
    ['Below ground', status.ground == null ? 'no ground' : worst('below_ground_vertices', one)],
    ['Contact pairs kept', sum.contacts_kept_fraction ? worst('contacts_kept_fraction', pctOf) : 'no contact pairs'],
    ['Ground contacts kept', sum.ground_kept_fraction ? worst('ground_kept_fraction', pctOf) : '—'],
    ['Foot sliding', t.foot_sliding_mm ? `${t.foot_sliding_mm.max.toFixed(2)} mm max` : '—'],
    ['Smoothness', t.smoothness_ratio == null ? '—' : `${t.smoothness_ratio.toFixed(2)} × the source's`],
    ['Edge length error', worst('edge_error_mean_pct', (v) => `${v.toFixed(2)} %`)],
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
      state.viewer.setWireframe($('wire-toggle').checked);
      state.viewer.setTexture($('texture-toggle').checked);
      showViews();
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
  const sequence = status.kind === 'sequence';
  try {
    view.inputs ??= (async () => {
      viewer.clear();
      $('viewer').dataset.loaded = '';
      $('viewer-message').textContent = sequence ? 'Loading the source frames…' : 'Loading meshes…';
      // a sequence job's source view plays its source frames (an animated GLB, as its result)
      const inputs = status.links.inputs;
      if (!(await viewer.load({ source_pose: sequence ? inputs.source_frames : inputs.source_pose,
                                target_rest: inputs.target_rest }, up, current))) return;
      showTextureToggle();
      const naive = $('overlay').querySelector('[value=naive]');
      naive.disabled = !inputs.target_pose_naive;  // a bundled case's only
      if ($('overlay').value === 'naive' && naive.disabled) $('overlay').value = '';
      showOverlay();
      showGround(status);
      if (sequence) setupTimeline(status);
      $('viewer').dataset.loaded = 'inputs';
    })();
    await view.inputs;
    if (!current()) return;
    if (!withResult) {
      if (!view.result) $('viewer-message').textContent = viewerHint();
      return;
    }
    view.result ??= (async () => {
      // a sequence onto a skinned target: the target's own file, its clip played by the viewer's mixer on its
      // skeleton (viewer.js loadView); any other: its frames as vertex animation, stepped on the CPU
      if (!(await viewer.load({ result: status.links.result_glb }, up, current))) return;
      const rig = viewer.meshes.result?.userData.rig;
      if (rig) $('result-label').textContent = `Result · on its skeleton (${rig.joints} joints)`;
      showTextureToggle();
      $('viewer-message').textContent = '';
      showGround(status);
      if (sequence) setupTimeline(status);  // the result's frames join the source's, in step
      else await Promise.all([loadHighlights(id, current), loadSnapshots(id, current)]);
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
  const lastIt = state.snapshots.iterations.at(-1);
  $('snapshot-value').textContent = `${it} / ${lastIt}`;
  $('snapshot-slider').setAttribute('aria-valuetext', `Iteration ${it} of ${lastIt}`);
  return it;
}

async function scrub() {
  if (!state.snapshots || !state.viewer) return;
  const it = showSnapshotLabel();
  const last = Number($('snapshot-slider').value) === state.snapshots.iterations.length - 1;
  $('result-label').textContent = last ? 'Result' : `Iteration ${it}`;
  // the highlights are the final result's: the API keeps none per snapshot, so an iteration shows none
  state.viewer.setResultFlags(last);
  $('snapshot-note').hidden = last;
  await state.viewer.showResultPositions(last ? state.job.links.result_glb : state.snapshots.links[String(it)]);
}

// The Texture toggle: offered when a mesh shown has a texture of its own (a textured target and its result).
function showTextureToggle() {
  $('texture-toggle').disabled = !state.viewer?.hasTexture();
}

// The ground grid at the height the solver used (status.ground: a sequence's from the submit, a pose job's
// once finished), if there is one.
function showGround(status) {
  const ground = status.ground ?? state.job?.ground;
  $('grid-toggle').disabled = ground == null;
  state.viewer.setGround(ground != null && $('grid-toggle').checked ? ground : null);
}

// ---------------------------------------------------------------- animation
// The frames of the open sequence job: the source frames and (once finished) the result, shown in step; the
// slider, the steps, loop and speed are the player's, the chart under them the per-frame quality of the report.
// Times are the clip's own (frame k at k / the job's fps), whatever speed it plays at.
function setupTimeline(status) {
  const frames = state.viewer.frameCount();
  if (!frames) return;
  Object.assign(state.player, { frames, fps: status.fps || 30 });
  const slider = $('frame-slider');
  slider.max = String(frames - 1);
  if (!state.player.playing) playAtSpeed();
  $('clip-fps').textContent = `(the clip: ${frames} frames at ${state.player.fps} fps, ` +
                              `the last at ${clipTime(frames - 1)} s)`;
  $('timeline').hidden = false;
  showFrame(Math.min(state.player.frame, frames - 1));
  drawFrames();
}

// Seconds of frame k into the clip (frame 0 at 0 s), as text to the hundredth.
function clipTime(k) {
  return (k / state.player.fps).toFixed(2);
}

function showFrame(k) {
  state.player.frame = k;
  state.viewer?.showFrame(k);
  const slider = $('frame-slider');
  slider.value = String(k);
  const text = `Frame ${k + 1} of ${state.player.frames}`;
  slider.setAttribute('aria-valuetext', text);
  $('frame-value').textContent = `${k + 1} / ${state.player.frames} · ${clipTime(k)} s`;
  Object.assign($('timeline').dataset, { frame: String(k), time: clipTime(k) });
  drawFrames();
  renderFrameFigures(k);
}

// One frame back or forward (delta -1 or 1), paused; past either end it wraps when Loop is on, else stays.
function step(delta) {
  const n = state.player.frames;
  if (!n) return;
  stopPlaying();
  const k = state.player.frame + delta;
  showFrame($('loop-toggle').checked ? (k + n) % n : Math.min(n - 1, Math.max(0, k)));
}

// The speed chosen plays the clip at that multiple of its own frame rate (the fps field then says which rate).
function playAtSpeed() {
  const speed = Number($('play-speed').value);
  if (speed) $('play-fps').value = String(+(state.player.fps * speed).toFixed(3));
  if (state.player.playing) { stopPlaying(); play(); }
}

// A rate typed in: the speed list shows its multiple when it is one of them, else "other".
function playAtFps() {
  const speed = Number($('play-fps').value) / state.player.fps;
  const listed = [...$('play-speed').options].find((o) => o.value && Math.abs(Number(o.value) - speed) < 1e-3);
  $('play-speed').value = listed ? listed.value : '';
  if (state.player.playing) { stopPlaying(); play(); }
}

// The report's per-frame rows (finished jobs): penetrating vertices and contacts kept on the measured frames
// (sequence option quality_every), foot slide on every frame.
function frameSeries() {
  const q = state.job?.status === 'finished' ? state.job.quality : null;
  const measured = q?.per_frame || [];
  const at = (name, f = (v) => v) => measured.filter((m) => m[name] != null).map((m) => [m.frame, f(m[name])]);
  return [
    { label: 'Penetrating vertices', unit: '', points: at('penetrating_vertices'), colour: '#e02020' },
    { label: 'Contact pairs kept', unit: '%', points: at('contacts_kept_fraction', (v) => v * 100), colour: '#18a53a',
      floor: 100 },
    { label: 'Ground contacts kept', unit: '%', points: at('ground_kept_fraction', (v) => v * 100), colour: '#1f7a8c',
      floor: 100 },
    { label: 'Foot slide', unit: 'mm', points: (q?.temporal?.foot_sliding_mm?.per_frame || []).map((v, k) => [k, v]),
      colour: '#f0a020' },
  ];
}

// The figures of the frame shown, beside it: the report's measures where that frame was measured (every
// quality_every-th), the foot slide on every frame; nothing before the job has finished.
function renderFrameFigures(k) {
  const q = state.job?.status === 'finished' ? state.job.quality : null;
  const box = $('frame-figures');
  box.dataset.frame = String(k);
  if (!q) { box.replaceChildren(); return; }
  const m = (q.per_frame || []).find((f) => f.frame === k);
  const slide = q.temporal?.foot_sliding_mm?.per_frame?.[k];
  const pctOf = (v) => (v == null ? '—' : `${Math.round(v * 100)} %`);
  const measured = (q.per_frame || []).map((f) => f.frame);  // every quality_every-th frame
  const every = measured.length > 1 ? measured[1] - measured[0] : null;
  const rows = m ? [
    ['Penetrating vertices', `${m.penetrating_vertices ?? 0}` +
                             (m.penetration_max_depth_mm ? ` (${m.penetration_max_depth_mm.toFixed(1)} mm deep)` : '')],
    ['Contact pairs kept', pctOf(m.contacts_kept_fraction)],
    ['Ground contacts kept', pctOf(m.ground_kept_fraction)],
    ['Edge length error', m.edge_error_mean_pct == null ? '—' : `${m.edge_error_mean_pct.toFixed(2)} % mean`],
  ] : [['Measures', `not measured on this frame${every ? ` (one in ${every} is)` : ''}`]];
  rows.unshift(['Frame', `${k + 1} · ${clipTime(k)} s`]);
  if (slide != null) rows.push(['Foot slide', `${slide.toFixed(2)} mm`]);
  box.dataset.measured = String(!!m);
  box.replaceChildren(...rows.flatMap(([name, v]) => [
    Object.assign(document.createElement('dt'), { textContent: name }),
    Object.assign(document.createElement('dd'), { textContent: v })]));
}

function drawFrames() {
  const drawn = drawFrameChart($('frame-chart'), frameSeries(), state.player.frames, state.player.frame);
  Object.assign($('frame-chart').dataset, { rows: String(drawn), frame: String(state.player.frame) });
  $('frame-chart-caption').hidden = false;
}

function stopPlaying() {
  cancelAnimationFrame(state.player.raf);
  state.player.playing = false;
  state.player.raf = null;
  $('play-button').textContent = 'Play';
  $('play-button').setAttribute('aria-pressed', 'false');
}

// Play from the frame shown at the fps set, looping (or, Loop off, up to the last frame, then paused: Play there
// starts again from the first); requestAnimationFrame, so a slow browser drops frames rather than falling behind.
function play() {
  if (state.player.playing) { stopPlaying(); return; }
  const n = state.player.frames;
  if (!n) return;
  const loop = () => $('loop-toggle').checked;
  if (!loop() && state.player.frame === n - 1) showFrame(0);
  Object.assign(state.player, { playing: true, started: performance.now(), from: state.player.frame });
  $('play-button').textContent = 'Pause';
  $('play-button').setAttribute('aria-pressed', 'true');
  const tick = (now) => {
    if (!state.player.playing) return;
    const fps = Math.max(0.5, Number($('play-fps').value) || state.player.fps);
    // a frame's timestamp may precede the click's performance.now(): never a negative time
    const elapsed = Math.max(0, now - state.player.started) / 1000;
    const at = state.player.from + Math.floor(elapsed * fps);
    if (!loop() && at >= n - 1) { showFrame(n - 1); stopPlaying(); return; }
    const k = at % n;
    if (k !== state.player.frame) showFrame(k);
    state.player.raf = requestAnimationFrame(tick);
  };
  state.player.raf = requestAnimationFrame(tick);
}

// Over the result: the source pose, or a bundled case's naive transfer (loaded the first time it is asked for).
async function showOverlay() {
  const choice = $('overlay').value || null, view = state.view;
  if (choice === 'naive' && !state.viewer?.overlays.naive) {
    try {
      await state.viewer.loadOverlay('naive', state.job.links.inputs.target_pose_naive);
    } catch (err) {
      $('viewer-message').textContent = `Could not load the naive transfer: ${err.message}`;
      return;
    }
    if (state.view !== view || $('overlay').value !== 'naive') return;
  }
  state.viewer?.setOverlay(choice);
}

// Solo/hide: the views ticked under Show, at least one.
function showViews() {
  const boxes = [...document.querySelectorAll('.view-toggles input')];
  if (!boxes.some((b) => b.checked)) boxes.find((b) => b !== document.activeElement).checked = true;
  const shown = boxes.filter((b) => b.checked).map((b) => b.dataset.view);
  state.viewer?.setShown(shown);
  const labels = { source_pose: 'source-label', target_rest: 'target-label', result: 'result-label' };
  for (const [view, id] of Object.entries(labels)) $(id).hidden = !shown.includes(view);
  document.querySelector('.view-labels').style.gridTemplateColumns = `repeat(${shown.length}, 1fr)`;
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
  $('job-rows').addEventListener('click', jobAction);
  $('jobs-newer').addEventListener('click', () => { state.jobsOffset = Math.max(0, state.jobsOffset - JOBS_PAGE); refreshJobs(); });
  $('jobs-older').addEventListener('click', () => { state.jobsOffset += JOBS_PAGE; refreshJobs(); });
  $('resolve-button').addEventListener('click', resolve);
  $('highlight-toggle').addEventListener('change', (e) => state.viewer?.showHighlights(e.target.checked));
  $('snapshot-slider').addEventListener('input', scrub);
  $('play-button').addEventListener('click', play);
  $('frame-slider').addEventListener('input', () => {
    stopPlaying();
    showFrame(Number($('frame-slider').value));
  });
  $('play-fps').addEventListener('change', playAtFps);
  $('play-speed').addEventListener('change', playAtSpeed);
  $('step-back').addEventListener('click', () => step(-1));
  $('step-forward').addEventListener('click', () => step(1));
  $('frame-chart').addEventListener('click', (e) => {
    if (!state.player.frames) return;
    const box = e.target.getBoundingClientRect();
    stopPlaying();
    showFrame(Math.min(state.player.frames - 1, Math.max(0, Math.round(((e.clientX - box.left) / box.width) *
                                                                       (state.player.frames - 1)))));
  });
  $('motion-pose').addEventListener('change', showSource);
  $('motion-frames').addEventListener('change', showSource);
  $('motion-animated').addEventListener('change', showSource);
  $('frame-all').addEventListener('click', () => state.viewer?.frame());
  $('grid-toggle').addEventListener('change', () => state.job && state.viewer && showGround(state.job));
  $('wire-toggle').addEventListener('change', (e) => state.viewer?.setWireframe(e.target.checked));
  $('texture-toggle').addEventListener('change', (e) => state.viewer?.setTexture(e.target.checked));
  $('overlay').addEventListener('change', showOverlay);
  document.querySelectorAll('.view-toggles input').forEach((box) => box.addEventListener('change', showViews));
  // f or Home frames all (not while typing, nor Home on a slider: it goes to its start)
  document.addEventListener('keydown', (e) => {
    if (e.ctrlKey || e.metaKey || e.altKey || !state.viewer) return;
    if (e.target.closest('input, select, textarea, [contenteditable]')) return;
    if (e.key === 'f' || e.key === 'Home') { e.preventDefault(); state.viewer.frame(); }
    if ((e.key === ',' || e.key === '.') && state.player.frames) step(e.key === ',' ? -1 : 1);  // as in Blender
  });
  $('downloads').addEventListener('click', downloadWithKey);
  // the skip link moves focus to the job view without touching the #job= address
  $('skip-link').addEventListener('click', (e) => { e.preventDefault(); $('job-view').focus(); });
  window.addEventListener('hashchange', () => openJob(jobFromHash()));
  // a Delete confirmed, its Undo time not yet over, when the page closes: sent now, as asked
  window.addEventListener('pagehide', () => state.deleting.forEach((timer, id) => {
    clearTimeout(timer);
    sendDelete(id, true);
  }));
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
