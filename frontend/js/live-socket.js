// The /ws/live stream, reopened by itself after any close with a growing delay (0.5 s to
// 5 s). Calls onFrame(frame) for each JSON frame and onState(state) with "connecting",
// "open" or "reconnecting".

const FIRST_RETRY_MS = 500;
const LONGEST_RETRY_MS = 5000;

export function connectLive({ onFrame, onState }) {
  const url = `${location.protocol === "https:" ? "wss" : "ws"}://${location.host}/ws/live`;
  let retryMs = FIRST_RETRY_MS;

  function open() {
    onState("connecting");
    const socket = new WebSocket(url);
    socket.addEventListener("open", () => {
      retryMs = FIRST_RETRY_MS;
      onState("open");
    });
    socket.addEventListener("message", (event) => onFrame(JSON.parse(event.data)));
    socket.addEventListener("close", () => {
      onState("reconnecting");
      setTimeout(open, retryMs);
      retryMs = Math.min(retryMs * 2, LONGEST_RETRY_MS);
    });
  }

  open();
}
