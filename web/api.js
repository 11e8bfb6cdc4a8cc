// The broker's REST API and its event stream, with the token in the Authorization header
// (never in the URL). EventSource cannot send a header, so the stream is read with fetch():
// blocks are parsed here, the last id is kept and sent back as Last-Event-ID on reconnect.

export class ApiError extends Error {
  constructor(status, body) {
    const error = (body && body.error) || {};
    super(error.message || `HTTP ${status}`);
    this.status = status;
    this.code = error.code || "http_error";
  }
}

export function client(token) {
  async function call(method, path, body) {
    const headers = { Authorization: `Bearer ${token}` };
    if (body !== undefined) headers["Content-Type"] = "application/json";
    const answer = await fetch(`api/v1${path}`, {
      method,
      headers,
      body: body === undefined ? undefined : JSON.stringify(body),
      cache: "no-store",
    });
    const text = await answer.text();
    const data = text ? JSON.parse(text) : null;
    if (!answer.ok) throw new ApiError(answer.status, data);
    return data;
  }
  return {
    get: (path) => call("GET", path),
    post: (path, body) => call("POST", path, body ?? {}),
    put: (path, body) => call("PUT", path, body),
  };
}

// One SSE block ("id: 1\nevent: ride\ndata: {...}") as {id, event, data}; comments (": x")
// carry an id too and give event null.
export function parseBlock(block) {
  let id = null;
  let event = null;
  const data = [];
  for (const line of block.split("\n")) {
    if (line.startsWith(":") || line === "") continue;
    const colon = line.indexOf(":");
    const field = colon < 0 ? line : line.slice(0, colon);
    let value = colon < 0 ? "" : line.slice(colon + 1);
    if (value.startsWith(" ")) value = value.slice(1);
    if (field === "id") id = value;
    else if (field === "event") event = value;
    else if (field === "data") data.push(value);
  }
  if (event === null && data.length) event = "message";
  return { id, event, data: data.length ? JSON.parse(data.join("\n")) : null };
}

// Follow the event stream until stop() is called: onEvent(kind, data) for each event,
// onState("live" | "reconnecting" | "offline", detail) for the connection, onOpen() after
// each (re)connection, before its first event (the caller re-reads state then).
export function follow(token, { onEvent, onState, onOpen }) {
  let lastId = null;
  let stopped = false;
  let controller = null;
  let delay = 250;

  async function once() {
    controller = new AbortController();
    const headers = { Authorization: `Bearer ${token}`, Accept: "text/event-stream" };
    if (lastId) headers["Last-Event-ID"] = lastId;
    const answer = await fetch("api/v1/events", {
      headers,
      signal: controller.signal,
      cache: "no-store",
    });
    if (!answer.ok) throw new ApiError(answer.status, await answer.json().catch(() => null));
    const reader = answer.body.pipeThrough(new TextDecoderStream()).getReader();
    let buffer = "";
    let opened = false;
    for (;;) {
      const { value, done } = await reader.read();
      if (done) return;
      buffer += value.replace(/\r\n?/g, "\n");
      let end;
      while ((end = buffer.indexOf("\n\n")) >= 0) {
        const block = buffer.slice(0, end);
        buffer = buffer.slice(end + 2);
        const { id, event, data } = parseBlock(block);
        if (id) lastId = id;
        if (!opened) {
          opened = true;
          delay = 250;
          onState("live");
          await onOpen();
        }
        if (event) onEvent(event, data);
      }
    }
  }

  (async () => {
    while (!stopped) {
      try {
        await once();
        if (!stopped) onState("reconnecting", "the broker closed the stream");
      } catch (error) {
        if (stopped) break;
        if (error.status === 401 || error.status === 403) {
          onState("offline", error.message);
          return;
        }
        onState("reconnecting", error.message || String(error));
      }
      await new Promise((resolve) => setTimeout(resolve, delay));
      delay = Math.min(delay * 2, 4000);
    }
  })();

  return {
    stop() {
      stopped = true;
      if (controller) controller.abort();
    },
  };
}
