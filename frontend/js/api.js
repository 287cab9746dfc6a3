// REST client of the flexlab backend (backend/app/API.md). Reads need no token; a mutating
// request carries the operator token, asked for once and kept in sessionStorage for the
// browser session. Control requests also carry the page's control lease: one lease per
// page (never shared with another tab), taken on first use, renewed by a heartbeat well
// inside its TTL, released when the page is left. A page's control requests go out one at
// a time, in the order they were made (a gain typed before Start reaches the server first).

const TOKEN_KEY = "flexlab.operatorToken";
const tokenListeners = new Set();
const leaseListeners = new Set();
/** This page's lease id (null: none held); module state, so a duplicated tab never shares it. */
let leaseId = null;
let heartbeat = null;
let controlQueue = Promise.resolve();

export class ApiError extends Error {
  constructor(status, message, body = null) {
    super(message);
    this.status = status;
    this.body = body; // the server's JSON answer (a pre-flight 409's `analysis`)
  }
}

export function operatorToken() {
  return sessionStorage.getItem(TOKEN_KEY);
}

export function onTokenChange(listener) {
  tokenListeners.add(listener);
  listener(operatorToken());
}

function setToken(token) {
  if (token) sessionStorage.setItem(TOKEN_KEY, token);
  else sessionStorage.removeItem(TOKEN_KEY);
  for (const listener of tokenListeners) listener(token);
}

/** Gives the control lease back (if held) and forgets the token. */
export function forgetToken() {
  releaseLease();
  setToken(null);
}

let pendingTokenRequest = null;

/** Shows the token dialog; resolves to the token entered, or null if cancelled. */
export function askForToken(reason = "") {
  pendingTokenRequest ??= new Promise((resolve) => {
    const dialog = document.getElementById("token-dialog");
    const input = dialog.querySelector("input[name=token]");
    dialog.querySelector(".token-reason").textContent = reason;
    input.value = "";
    dialog.addEventListener(
      "close",
      () => {
        pendingTokenRequest = null;
        const token = dialog.returnValue === "ok" ? input.value.trim() : "";
        if (token) setToken(token);
        resolve(token || null);
      },
      { once: true },
    );
    dialog.showModal();
  });
  return pendingTokenRequest;
}

function errorMessage(status, body) {
  return typeof body?.detail === "string" ? body.detail : `HTTP ${status}`;
}

async function send(method, path, body) {
  const headers = { Accept: "application/json" };
  const token = operatorToken();
  if (token && method !== "GET") headers.Authorization = `Bearer ${token}`;
  if (leaseId && method !== "GET") headers["X-Lease-Id"] = leaseId;
  if (body !== undefined) headers["Content-Type"] = "application/json";
  return fetch(path, {
    method,
    headers,
    body: body === undefined ? undefined : JSON.stringify(body),
  });
}

/** One request; JSON in and out. A mutating request without a valid token asks for one
 *  and is sent again once. Throws ApiError with the server's message otherwise. */
export async function api(method, path, body) {
  let response = await send(method, path, body);
  if (response.status === 401 && method !== "GET") {
    const hadToken = operatorToken() !== null;
    if (hadToken) forgetToken();
    const token = await askForToken(hadToken ? "The token was refused." : "");
    if (token === null) throw new ApiError(401, "operator token needed");
    response = await send(method, path, body);
    if (response.status === 401) forgetToken(); // a wrong token leaves the page a viewer
  }
  const payload = response.status === 204 ? null : await response.json().catch(() => null);
  if (!response.ok) {
    throw new ApiError(response.status, errorMessage(response.status, payload), payload);
  }
  return payload;
}

/** Calls `listener(held)` now and whenever this page takes or loses its lease (`held`:
 *  false, "taken over" when another page took it, or "held elsewhere" when a control
 *  request found another page or script holding it). */
export function onLeaseChange(listener) {
  leaseListeners.add(listener);
  listener(leaseId !== null);
}

function setLease(id, ttlSeconds, lost = false) {
  leaseId = id;
  clearInterval(heartbeat);
  heartbeat = id === null ? null : setInterval(renewLease, (ttlSeconds * 1000) / 3);
  for (const listener of leaseListeners) listener(id !== null || lost);
}

function takenOver(error) {
  return error.status === 409 && error.message.includes("taken over");
}

/** Takes the control lease (from another holder too if `takeOver`), or renews ours;
 *  resolves to whether the id changed. */
async function takeLease(takeOver = false) {
  const previous = leaseId;
  let lease;
  try {
    lease = await api("POST", "/api/lease", takeOver ? { take_over: true } : undefined);
  } catch (error) {
    if (takenOver(error)) setLease(null, 0, "taken over");
    else if (error.status === 409) setLease(null, 0, "held elsewhere");
    if (error.status === 409) {
      throw new ApiError(409, `another operator holds the control lease (${error.message})`);
    }
    throw error;
  }
  setLease(lease.lease_id, lease.expires_in_s);
  return lease.lease_id !== previous;
}

/** The heartbeat: renews the page's lease (never takes one: it runs beside the queue). */
async function renewLease() {
  if (leaseId === null) return;
  const renewing = leaseId;
  const response = await send("POST", "/api/lease").catch(() => null);
  if (response?.status === 409 && leaseId === renewing) {
    const detail = errorMessage(409, await response.json().catch(() => null));
    setLease(null, 0, detail.includes("taken over") ? "taken over" : false);
  }
}

/** Runs `task` after every control task queued before it (whatever their outcome). */
function enqueue(task) {
  const result = controlQueue.then(task, task);
  controlQueue = result.catch(() => {});
  return result;
}

/** A control request (controller, gains, runs, E-stop reset): queued behind this page's
 *  earlier ones, sent under its control lease. A 409 is retried once if it came from a
 *  lapsed lease that we could take anew; a lease taken over by another page is not. */
export function control(method, path, body) {
  return enqueue(async () => {
    if (leaseId === null) await takeLease();
    try {
      return await api(method, path, body);
    } catch (error) {
      if (takenOver(error)) {
        setLease(null, 0, "taken over");
        throw error;
      }
      if (error.status !== 409 || !(await takeLease())) throw error;
      return api(method, path, body);
    }
  });
}

/** Takes the control lease from whoever holds it (their next request gets 409 `taken
 *  over`); queued like a control request. */
export function takeOverLease() {
  return enqueue(() => takeLease(true));
}

/** Gives the control lease back, if we hold one; the next control request takes it anew.
 *  A `keepalive` fetch (unlike `navigator.sendBeacon` it sends the token and lease headers),
 *  so that it also goes out while the page is being closed. */
function releaseLease() {
  if (leaseId === null) return;
  const released = leaseId;
  setLease(null, 0);
  fetch("/api/lease", {
    method: "DELETE",
    headers: { Authorization: `Bearer ${operatorToken()}`, "X-Lease-Id": released },
    keepalive: true,
  });
}

// A closed or left tab does not keep other operators out until its lease expires.
window.addEventListener("pagehide", releaseLease);

export const get = (path) => api("GET", path);
export const post = (path, body) => api("POST", path, body);
export const del = (path) => api("DELETE", path);
