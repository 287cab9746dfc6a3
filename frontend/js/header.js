// The header every page shares: navigation, the operator token, and the E-stop, which is
// always visible. Also the token dialog that api.js opens.

import {
  askForToken,
  control,
  forgetToken,
  get,
  nameLeaseHolder,
  onLeaseChange,
  onTokenChange,
  operatorToken,
  post,
  takeOverLease,
} from "./api.js";

const ESTOP_POLL_MS = 2000;

const PAGES = [
  { href: "/", title: "Live" },
  { href: "/runs.html", title: "Runs" },
  { href: "/compare.html", title: "Compare" },
  { href: "/identification.html", title: "Identify" },
  { href: "/payloads.html", title: "Payloads" },
  { href: "/design.html", title: "Design" },
  { href: "/benchmark.html", title: "Benchmark" },
  { href: "/commission.html", title: "Commission" },
];

/** A page's name whichever address opened it: "/runs" and "/runs.html" are one. */
function pageName(path) {
  const name = path.replace(/\.html$/, "").replace(/\/index$/, "/");
  return name === "" ? "/" : name;
}

const HEADER_HTML = `
  <span class="brand">flexlab</span>
  <nav></nav>
  <span class="estop-state"></span>
  <span class="spacer"></span>
  <span class="lease-state" role="status"></span>
  <span class="token-state"></span>
  <button type="button" class="token-button"></button>
  <button type="button" class="take-over" hidden
    title="Another page or script has control of the rig">Take control</button>
  <button type="button" class="estop-reset" hidden>Reset E-stop</button>
  <button type="button" class="estop" title="Zero the motor current and latch">E-STOP</button>
`;

const DIALOG_HTML = `
  <form method="dialog">
    <p><strong>Operator token</strong></p>
    <p>Changing the rig needs the operator token. It is kept for this browser session.</p>
    <p class="token-reason"></p>
    <input name="token" type="password" autocomplete="off" size="40" required>
    <p class="row"><button value="ok" class="primary">Use token</button>
    <button value="cancel" formnovalidate>Cancel</button></p>
  </form>
`;

let header;

/** Fills the page's <header> and adds the token dialog; `report(error)` shows failures. */
export function mountHeader(report) {
  header = document.querySelector("header.app-header");
  header.innerHTML = HEADER_HTML;
  const nav = header.querySelector("nav");
  for (const page of PAGES) {
    const link = document.createElement("a");
    link.href = page.href;
    link.textContent = page.title;
    if (pageName(page.href) === pageName(location.pathname)) {
      link.setAttribute("aria-current", "page");
      nameLeaseHolder(`the ${page.title} page in another tab`);
    }
    nav.append(link);
  }

  const dialog = document.createElement("dialog");
  dialog.id = "token-dialog";
  dialog.className = "token-dialog";
  dialog.innerHTML = DIALOG_HTML;
  document.body.append(dialog);

  const tokenButton = header.querySelector(".token-button");
  onTokenChange((token) => {
    header.querySelector(".token-state").textContent = token ? "operator" : "viewer";
    tokenButton.textContent = token ? "Forget token" : "Enter token";
  });
  tokenButton.addEventListener("click", () => {
    if (operatorToken()) forgetToken();
    else askForToken();
  });

  const guarded = (action) => () => action().catch(report);
  header.querySelector(".estop").addEventListener(
    "click",
    guarded(() => post("/api/estop", { reason: "E-stop button in the dashboard" })),
  );
  const takeOver = header.querySelector(".take-over");
  const leaseState = header.querySelector(".lease-state");
  onLeaseChange((held, notice) => {
    takeOver.hidden = held !== "taken over" && held !== "held elsewhere";
    leaseState.textContent = takeOver.hidden ? "" : notice;
  });
  takeOver.addEventListener(
    "click",
    guarded(async () => {
      const question = "Another page or script has control of the rig. Take control from it?";
      if (window.confirm(question)) await takeOverLease();
    }),
  );
  header.querySelector(".estop-reset").addEventListener(
    "click",
    guarded(() => control("POST", "/api/estop/reset")),
  );
}

/** Shows the E-stop state from a status: latched or not, and why. */
export function showEstop(latched, reason) {
  header.classList.toggle("estop-latched", latched);
  header.querySelector(".estop-state").textContent = latched
    ? `E-STOP LATCHED${reason ? `: ${reason}` : ""}`
    : "";
  header.querySelector(".estop-reset").hidden = !latched;
}

/** On pages without the live stream: keeps the E-stop state current from GET /api/status. */
export function followEstop() {
  const poll = () =>
    get("/api/status")
      .then((status) => showEstop(status.estop, status.estop_reason))
      .catch(() => {});
  poll();
  setInterval(poll, ESTOP_POLL_MS);
}
