// REST client of the flexlab backend (backend/app/API.md). Reads need no token; a mutating
// request carries the operator token, asked for once and kept in sessionStorage for the
// browser session. Control requests also carry the control lease, taken on first use.

const TOKEN_KEY = "flexlab.operatorToken";
const LEASE_KEY = "flexlab.leaseId";
const tokenListeners = new Set();

export class ApiError extends Error {
  constructor(status, message, body = null) {
    super(message);
    this.status = status;
    this.body = body; // the error body: a 409 "predicted unstable" carries its `analysis`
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
  const leaseId = sessionStorage.getItem(LEASE_KEY);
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
  if (!response.ok) throw new ApiError(response.status, errorMessage(response.status, payload), payload);
  return payload;
}

/** Takes the control lease, or renews ours; resolves to whether the id changed. */
async function takeLease() {
  const previous = sessionStorage.getItem(LEASE_KEY);
  let lease;
  try {
    lease = await api("POST", "/api/lease");
  } catch (error) {
    if (error.status === 409) {
      throw new ApiError(409, `another operator holds the control lease (${error.message})`);
    }
    throw error;
  }
  sessionStorage.setItem(LEASE_KEY, lease.lease_id);
  return lease.lease_id !== previous;
}

/** A control request (controller, gains, runs, E-stop reset): sent under our control
 *  lease. A 409 is retried once if it came from a lapsed lease that we could take anew. */
export async function control(method, path, body) {
  if (!sessionStorage.getItem(LEASE_KEY)) await takeLease();
  try {
    return await api(method, path, body);
  } catch (error) {
    if (error.status !== 409 || !(await takeLease())) throw error;
    return api(method, path, body);
  }
}

/** Gives the control lease back, if we hold one; the next control request takes it anew.
 *  Sent with keepalive, so that it also goes out while the page is being left. */
function releaseLease() {
  const leaseId = sessionStorage.getItem(LEASE_KEY);
  if (!leaseId) return;
  sessionStorage.removeItem(LEASE_KEY);
  fetch("/api/lease", {
    method: "DELETE",
    headers: { Authorization: `Bearer ${operatorToken()}`, "X-Lease-Id": leaseId },
    keepalive: true,
  });
}

// A closed or left tab does not keep other operators out until its lease expires.
window.addEventListener("pagehide", releaseLease);

export const get = (path) => api("GET", path);
export const post = (path, body) => api("POST", path, body);
export const del = (path) => api("DELETE", path);
