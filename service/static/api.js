// The service's HTTP API as the page uses it. Every 4xx answer is {"detail": {code, field, file, reason}};
// ApiError keeps that detail so the form can show the reason next to the field it names.

const KEY_STORAGE = 'shape-transfer-api-key';

export class ApiError extends Error {
  constructor(status, detail) {
    super(detail?.reason || `HTTP ${status}`);
    this.status = status;
    this.detail = detail || { code: 'error', reason: `HTTP ${status}` };
  }
}

export function apiKey() {
  return localStorage.getItem(KEY_STORAGE) || '';
}

export function setApiKey(key) {
  if (key) localStorage.setItem(KEY_STORAGE, key); else localStorage.removeItem(KEY_STORAGE);
}

export function authHeaders() {
  const key = apiKey();
  return key ? { 'X-API-Key': key } : {};
}

async function request(path, init = {}) {
  const response = await fetch(path, { ...init, headers: { ...authHeaders(), ...(init.headers || {}) } });
  if (!response.ok) {
    let detail = null;
    try { detail = (await response.json()).detail; } catch { /* not JSON: keep the status */ }
    throw new ApiError(response.status, typeof detail === 'object' ? detail : { code: 'error', reason: String(detail) });
  }
  return response;
}

const json = async (path, init) => (await request(path, init)).json();

export const listExamples = (kind = 'pose') => json(`/v1/examples?kind=${kind}`);
export const listJobs = (limit = 20, offset = 0) => json(`/v1/jobs?limit=${limit}&offset=${offset}`);
export const getJob = (id) => json(`/v1/jobs/${id}`);
export const getEnergy = (id) => json(`/v1/jobs/${id}/energy`);
export const getHighlights = (id) => json(`/v1/jobs/${id}/highlights`);
export const getContacts = (id, vertices = false) => json(`/v1/jobs/${id}/contacts${vertices ? '?vertices=true' : ''}`);
export const getSnapshots = (id) => json(`/v1/jobs/${id}/snapshots`);
export const cancelJob = (id) => json(`/v1/jobs/${id}`, { method: 'DELETE' });
// a finished, failed or cancelled job and its files (204); keepalive: sent even as the page closes
export const deleteJob = (id, keepalive = false) => request(`/v1/jobs/${id}?purge=true`, { method: 'DELETE', keepalive });

// formData: FormData with `example` or the four files, plus `options` (JSON text)
export const submitJob = (formData) => json('/v1/jobs', { method: 'POST', body: formData });

// A file of the API as {blob, filename} (downloads when a key is needed: a plain link cannot send the header);
// filename: the one the API's Content-Disposition gives, if any.
export async function fetchDownload(path) {
  const response = await request(path);
  const match = /filename="?([^";]+)"?/.exec(response.headers.get('content-disposition') || '');
  return { blob: await response.blob(), filename: match ? match[1] : null };
}

export const TERMINAL = new Set(['finished', 'failed', 'cancelled']);

// Follow a job until it ends: Server-Sent Events, or polling GET /v1/jobs/{id} when EventSource is missing,
// a key is needed (EventSource cannot send headers) or the stream breaks. onStatus(JobStatus-like),
// onProgress(progress with energies). Returns a stop() function.
export function followJob(id, { onStatus, onProgress, onDone }) {
  let stopped = false, source = null, timer = null;
  const stop = () => { stopped = true; source?.close(); clearTimeout(timer); };

  const poll = async () => {
    if (stopped) return;
    try {
      const status = await getJob(id);
      onStatus(status);
      if (status.progress) onProgress({ ...status.progress, energies: status.energies });
      if (TERMINAL.has(status.status)) { stopped = true; onDone(status); return; }
    } catch (err) {
      if (err instanceof ApiError && err.status === 404) { stopped = true; return; }
    }
    timer = setTimeout(poll, 1000);
  };

  if (!window.EventSource || apiKey()) { poll(); return stop; }
  source = new EventSource(`/v1/jobs/${id}/events`);
  source.addEventListener('status', (e) => onStatus(JSON.parse(e.data)));
  source.addEventListener('progress', (e) => onProgress(JSON.parse(e.data)));
  source.addEventListener('done', (e) => {
    source.close();
    if (!stopped) { stopped = true; const status = JSON.parse(e.data); onStatus(status); onDone(status); }
  });
  // EventSource would reconnect forever (and replay a finished stream); switch to polling instead.
  source.onerror = () => { if (!stopped) { source.close(); source = null; poll(); } };
  return stop;
}
