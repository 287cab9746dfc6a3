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

/** Whether the server takes `token` (POST /api/token, which changes nothing); null if it
 *  did not answer. */
async function tokenAccepted(token) {
  const response = await fetch("/api/token", {
    method: "POST",
    headers: { Authorization: `Bearer ${token}` },
  }).catch(() => null);
  if (response === null || (response.status !== 204 && response.status !== 401)) return null;
  return response.status === 204;
}

/** Shows the token dialog; resolves to the token entered, or null if cancelled. A token is
 *  checked with the server when it is entered: a wrong one is said so in the dialog, which
 *  stays open (the page stays a viewer), never kept until a change fails. */
export function askForToken(reason = "") {
  pendingTokenRequest ??= new Promise((resolve) => {
    const dialog = document.getElementById("token-dialog");
    const form = dialog.querySelector("form");
    const input = dialog.querySelector("input[name=token]");
    const reasonBox = dialog.querySelector(".token-reason");
    reasonBox.textContent = reason;
    input.value = "";
    const submit = async (event) => {
      if (event.submitter?.value !== "ok") return; // Cancel closes the dialog
      event.preventDefault();
      const token = input.value.trim();
      reasonBox.textContent = "Checking the token…";
      const accepted = await tokenAccepted(token);
      if (accepted) {
        setToken(token);
        dialog.close("ok");
        return;
      }
      reasonBox.textContent =
        accepted === null
          ? "The server did not answer: the token could not be checked. Try again."
          : "That token is wrong: the server refused it. Check it and enter it again.";
      input.select();
    };
    form.addEventListener("submit", submit);
    dialog.addEventListener(
      "close",
      () => {
        form.removeEventListener("submit", submit);
        pendingTokenRequest = null;
        resolve(dialog.returnValue === "ok" ? operatorToken() : null);
      },
      { once: true },
    );
    dialog.returnValue = "";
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

/** Calls `listener(held, notice)` now and whenever this page takes or loses its lease
 *  (`held`: false, "taken over" when another page took it, or "held elsewhere" when a
 *  control request found another page or script holding it; `notice`: that in a few
 *  words, "Control taken over by the Design page in another tab", or ""). */
export function onLeaseChange(listener) {
  leaseListeners.add(listener);
  listener(leaseId !== null, "");
}

function setLease(id, ttlSeconds, lost = false, notice = "") {
  leaseId = id;
  clearInterval(heartbeat);
  heartbeat = id === null ? null : setInterval(renewLease, (ttlSeconds * 1000) / 3);
  for (const listener of leaseListeners) listener(id !== null || lost, notice);
}

/** How this page names itself to the one it takes control from ("the Design page in
 *  another tab"); set by the header. */
let holderName = null;

export function nameLeaseHolder(name) {
  holderName = name;
}

/** The server's lease refusal (a 409 with `lease`), or null for any other error. */
function leaseRefusal(error) {
  return error?.status === 409 ? (error.body?.lease ?? null) : null;
}

function holderOf(lease) {
  return lease.holder ?? "another page or script";
}

/** A lease refusal in an operator's words: who holds control and the button to press. */
function leaseWords(lease) {
  const who = holderOf(lease);
  if (lease.taken_over) {
    return `Control of the rig was taken over by ${who}: press Take control (top right) to take it back.`;
  }
  const capitalised = who.charAt(0).toUpperCase() + who.slice(1);
  return `${capitalised} has control of the rig: press Take control (top right) to take it over, or wait until it lets go.`;
}

/** Marks the lease lost to `lease` (a refusal) and returns the error to throw for it. */
function lost(lease) {
  const [kind, notice] = lease.taken_over ? ["taken over", "taken over by"] : ["held elsewhere", "held by"];
  setLease(null, 0, kind, `Control ${notice} ${holderOf(lease)}`);
  return new ApiError(409, leaseWords(lease), { lease });
}

/** Takes the control lease (from another holder too if `takeOver`), or renews ours;
 *  resolves to whether the id changed. */
async function takeLease(takeOver = false) {
  const previous = leaseId;
  let lease;
  try {
    lease = await api("POST", "/api/lease", { take_over: takeOver, holder: holderName ?? undefined });
  } catch (error) {
    const refusal = leaseRefusal(error);
    throw refusal ? lost(refusal) : error;
  }
  setLease(lease.lease_id, lease.expires_in_s);
  return lease.lease_id !== previous;
}

/** The heartbeat: renews the page's lease (never takes one: it runs beside the queue). A
 *  lease taken over is said so at once, without waiting for this page's next change. */
async function renewLease() {
  if (leaseId === null) return;
  const renewing = leaseId;
  const response = await send("POST", "/api/lease").catch(() => null);
  if (response?.status === 409 && leaseId === renewing) {
    const lease = (await response.json().catch(() => null))?.lease;
    if (lease) lost(lease);
    else setLease(null, 0);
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
      const refusal = leaseRefusal(error);
      if (refusal?.taken_over) throw lost(refusal);
      if (refusal === null || !(await takeLease())) throw error;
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
