// proto.js - the page's client of the Foxglove WebSocket protocol v1 (subprotocol
// foxglove.websocket.v1), the same protocol Foxglove itself speaks to physarum-web.
// It subscribes to channels by topic and calls the command service; nothing else.

const SUBPROTOCOL = "foxglove.websocket.v1";
const enc = new TextEncoder();
const dec = new TextDecoder();

export class FoxClient {
  // url: ws://host:port/?token=...; handlers: {open, close, status, message(topic, obj, recvNs)}
  constructor(url, handlers) {
    this.handlers = handlers;
    this.channels = new Map(); // topic -> channel
    this.subs = new Map();     // subscription id -> topic
    this.wanted = new Set();
    this.service = null;
    this.pending = new Map();  // call id -> {resolve, reject}
    this.nextSub = 1;
    this.nextCall = 1;
    this.info = null;
    this.ws = new WebSocket(url, [SUBPROTOCOL]);
    this.ws.binaryType = "arraybuffer";
    this.ws.onmessage = (e) => this.#onMessage(e.data);
    this.ws.onclose = (e) => {
      for (const p of this.pending.values()) p.reject(new Error("connection closed"));
      this.pending.clear();
      handlers.close?.(e);
    };
  }

  // subscribe asks for topic's messages, now or as soon as it is advertised.
  subscribe(topic) {
    this.wanted.add(topic);
    this.#trySubscribe(topic);
  }

  #trySubscribe(topic) {
    const ch = this.channels.get(topic);
    if (!ch || [...this.subs.values()].includes(topic)) return;
    const id = this.nextSub++;
    this.subs.set(id, topic);
    this.#send({ op: "subscribe", subscriptions: [{ id, channelId: ch.id }] });
  }

  // call sends one request of msgs/PROTOCOL.md to the daemon; resolves to its reply
  // (whatever its "ok"), rejects with the bridge's reason when there is none.
  call(request) {
    return new Promise((resolve, reject) => {
      if (!this.service || this.ws.readyState !== WebSocket.OPEN) {
        reject(new Error("not connected"));
        return;
      }
      const callId = this.nextCall++;
      const body = enc.encode(JSON.stringify(request));
      const encoding = enc.encode("json");
      const buf = new Uint8Array(13 + encoding.length + body.length);
      const v = new DataView(buf.buffer);
      v.setUint8(0, 0x02);
      v.setUint32(1, this.service.id, true);
      v.setUint32(5, callId, true);
      v.setUint32(9, encoding.length, true);
      buf.set(encoding, 13);
      buf.set(body, 13 + encoding.length);
      this.pending.set(callId, { resolve, reject });
      this.ws.send(buf);
    });
  }

  #send(obj) {
    if (this.ws.readyState === WebSocket.OPEN) this.ws.send(JSON.stringify(obj));
  }

  #onMessage(data) {
    if (typeof data === "string") {
      this.#onText(JSON.parse(data));
      return;
    }
    const v = new DataView(data);
    const op = v.getUint8(0);
    if (op === 0x01) {
      const topic = this.subs.get(v.getUint32(1, true));
      if (!topic) return;
      const recvNs = v.getBigUint64(5, true);
      const text = dec.decode(new Uint8Array(data, 13));
      this.handlers.message?.(topic, JSON.parse(text), recvNs);
    } else if (op === 0x03) {
      const callId = v.getUint32(5, true);
      const elen = v.getUint32(9, true);
      const p = this.pending.get(callId);
      this.pending.delete(callId);
      p?.resolve(JSON.parse(dec.decode(new Uint8Array(data, 13 + elen))));
    }
  }

  #onText(m) {
    switch (m.op) {
      case "serverInfo":
        this.info = m;
        break;
      case "advertise":
        for (const ch of m.channels) this.channels.set(ch.topic, ch);
        for (const t of this.wanted) this.#trySubscribe(t);
        break;
      case "advertiseServices":
        this.service = m.services.find((s) => s.name === "/physarum/command") || null;
        this.handlers.open?.(this);
        break;
      case "serviceCallFailure": {
        const p = this.pending.get(m.callId);
        this.pending.delete(m.callId);
        p?.reject(new Error(m.message));
        break;
      }
      case "status":
        this.handlers.status?.(m);
        break;
      default:
        break;
    }
  }
}
