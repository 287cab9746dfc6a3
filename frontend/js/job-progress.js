// A job of the process pool (POST /api/design/pd-surface, POST /api/benchmark) followed to
// its end: GET /api/jobs/{id} polled, its progress shown in a <progress> and a line of text.

import { get } from "./api.js";

const POLL_MS = 300;

/** Polls the job until it is no longer running; resolves to its last state. */
export async function waitForJob(id, progress, state) {
  for (;;) {
    const job = await get(`/api/jobs/${id}`);
    progress.value = job.progress.fraction;
    state.textContent =
      job.status === "running"
        ? `${(100 * job.progress.fraction).toFixed(0)} % · ${job.progress.elapsed_s.toFixed(1)} s elapsed · ${
            job.progress.eta_s === null ? "–" : job.progress.eta_s.toFixed(1)
          } s left`
        : job.status;
    if (job.status !== "running") return job;
    await new Promise((resolve) => setTimeout(resolve, POLL_MS));
  }
}
