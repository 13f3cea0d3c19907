// A WebSocket that reconnects by itself (1 s, doubling to 10 s) and parses JSON text frames.
// `onState` hears "connecting", "open" and "closed" so a view can say the stream is down
// instead of showing the last values as if they were current.

import { wsUrl } from "./api.js";

export class LiveSocket {
  constructor(path, { onMessage, onState } = {}) {
    this.path = path;
    this.onMessage = onMessage ?? (() => {});
    this.onState = onState ?? (() => {});
    this.delayMs = 1000;
    this.closed = false;
    this.lastMessageAt = null;
    this.open();
  }

  open() {
    if (this.closed) return;
    this.onState("connecting");
    const ws = new WebSocket(wsUrl(this.path));
    this.ws = ws;
    ws.onopen = () => {
      this.delayMs = 1000;
      this.onState("open");
    };
    ws.onmessage = (ev) => {
      let msg;
      try {
        msg = JSON.parse(ev.data);
      } catch {
        console.warn("non-JSON frame on", this.path, ev.data);
        return;
      }
      this.lastMessageAt = performance.now();
      this.onMessage(msg);
    };
    ws.onclose = () => {
      this.onState("closed");
      if (this.closed) return;
      this.timer = setTimeout(() => this.open(), this.delayMs);
      this.delayMs = Math.min(10000, this.delayMs * 2);
    };
    ws.onerror = () => ws.close();
  }

  close() {
    this.closed = true;
    clearTimeout(this.timer);
    if (this.ws) this.ws.close();
  }
}
