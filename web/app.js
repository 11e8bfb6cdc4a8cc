// The operators' dashboard: log in, read the building's state over REST, follow the event
// stream, draw it, and let operators act (each action confirmed, its result shown).
import { client, follow } from "./api.js";
import { drawBuilding, drawCar, drawRobots, drawWaits } from "./picture.js";
import { alertsOf, carAlerts, robotPlaces, stepOf, CANCELLABLE, TERMINAL } from "./views.js";

const TOKEN_KEY = "fleet-broker-token";
const $ = (selector) => document.querySelector(selector);

// DOM built from text only (no innerHTML with data: robot names and messages are not ours)
function h(tag, attrs = {}, ...children) {
  const node = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (v === false || v === null || v === undefined) continue;
    if (k.startsWith("on")) node.addEventListener(k.slice(2), v);
    else if (k === "dataset") Object.assign(node.dataset, v);
    else node.setAttribute(k, v === true ? "" : v);
  }
  for (const c of children.flat()) if (c !== null && c !== undefined) node.append(c instanceof Node ? c : String(c));
  return node;
}

const time = (iso) => (iso ? new Date(iso).toLocaleTimeString() : "–");
const stamp = (iso) => (iso ? new Date(iso).toLocaleString() : "–");
const short = (id) => (id ? id.slice(0, 8) : "–");
const secondsLeft = (iso, now = Date.now()) => Math.max(0, (Date.parse(iso) - now) / 1000);

const state = {
  api: null,
  me: null,
  site: null,
  geometry: null,
  cars: new Map(), // id -> elevator view
  queues: new Map(), // id -> {plan, rides, waiting}
  rides: new Map(), // id -> ride (active ones, and ones that just ended)
  robots: new Map(), // id -> robot
  waits: [],
  alerts: [],
  stream: null,
};

const canAct = () => state.me && (state.me.role === "operator" || state.me.role === "admin");

// ------------------------------------------------------------------ login

async function login(token) {
  const api = client(token);
  const me = await api.get("/me");
  if (me.kind === "robot") throw new Error("a robot's token cannot use the dashboard: use an operator's");
  state.api = api;
  state.me = me;
  sessionStorage.setItem(TOKEN_KEY, token);
  $("#login").hidden = true;
  $("#dashboard").hidden = false;
  $("#logout").hidden = false;
  $("#whoami").textContent = `${me.subject} (${me.role}${canAct() ? "" : ", read only"})`;
  document.body.dataset.role = me.role;
  state.site = await api.get("/site");
  $("#site-name").textContent = state.site.name;
  state.geometry = drawBuilding($("#picture"), state.site);
  const carSelect = $("#history-car");
  for (const car of state.site.elevators) carSelect.append(h("option", {}, car.id));
  state.stream = follow(token, { onEvent, onState: showConnection, onOpen: resync });
  await Promise.all([loadHistory(), loadAudit()]);
}

function logout() {
  sessionStorage.removeItem(TOKEN_KEY);
  if (state.stream) state.stream.stop();
  location.reload();
}

function showConnection(how, detail) {
  const node = $("#connection");
  node.dataset.state = how;
  node.textContent = how === "live" ? "live" : how === "reconnecting" ? `disconnected: reconnecting… (${detail})` : `disconnected: ${detail}`;
}

// ------------------------------------------------------------------ state

// Every (re)connection re-reads everything: what happened while the stream was down (a broker
// restart gives no replay) is in the current state.
async function resync() {
  const api = state.api;
  const [cars, robots, active, waits] = await Promise.all([
    api.get("/elevators"),
    api.get("/robots"),
    api.get("/rides?active=true&limit=1000"),
    api.get("/stats/waits"),
  ]);
  state.cars = new Map(cars.map((c) => [c.id, c]));
  state.robots = new Map(robots.map((r) => [r.id, r]));
  state.rides = new Map(active.map((r) => [r.id, r]));
  state.waits = waits;
  for (const car of cars) for (const a of carAlerts(car, null)) addAlert(a);
  await Promise.all(cars.map((c) => loadQueue(c.id)));
  renderAll();
}

async function loadQueue(carId) {
  state.queues.set(carId, await state.api.get(`/elevators/${encodeURIComponent(carId)}/queue`));
}

const pending = new Map();
function soon(key, fn, ms = 150) {
  if (pending.has(key)) return;
  pending.set(key, setTimeout(async () => {
    pending.delete(key);
    try { await fn(); } catch (e) { console.warn(key, e); }
  }, ms));
}

function onEvent(kind, data) {
  if (kind === "ride") onRide(data);
  else if (kind === "elevator") onElevator(data);
  else if (kind === "alert") addAlert({ kind: "robot", text: `${data.robot_id}: ${data.message}`, at: data.at, key: `alert:${data.at}:${data.robot_id}` });
  else if (kind === "lagged") soon("resync", resync, 50);
}

function onRide(ride) {
  const before = state.rides.get(ride.id);
  if (before && before.updated_at > ride.updated_at) return; // older than what we have
  state.rides.set(ride.id, ride);
  for (const a of alertsOf(ride, before)) addAlert(a);
  if (before && before.state === "riding" && ride.state === "riding") soon(`stop:${ride.id}`, () => checkStop(ride.id));
  if (ride.state === "boarding" && (!before || before.state !== "boarding")) soon("waits", loadWaits, 300);
  if (TERMINAL.has(ride.state)) {
    setTimeout(() => { state.rides.delete(ride.id); renderRides(); }, 5000);
    if (ride.state === "cancelled") soon("audit", loadAudit, 300);
    soon("history", loadHistory, 1000);
  }
  for (const car of new Set([ride.elevator_id, before && before.elevator_id, ...carsServing(ride)])) {
    if (car) soon(`queue:${car}`, async () => { await loadQueue(car); renderQueue(car); }, 100);
  }
  soon("robots", loadRobots, 200);
  renderRides();
}

// A stop that was not verified as the ride's target (stay_in_car), with the broker's cause.
async function checkStop(rideId) {
  const ride = await state.api.get(`/rides/${encodeURIComponent(rideId)}`);
  const last = ride.history[ride.history.length - 1];
  if (last && last.event === "stay_in_car") {
    addAlert({ kind: "unverified", text: `${ride.elevator_id}: stop not verified for ${ride.robot_id} (${last.cause})`, at: last.at, key: `stop:${ride.id}:${last.seq}` });
  }
}

function carsServing(ride) {
  if (ride.elevator_id) return [];
  return state.site.elevators.filter((c) => c.floors.includes(ride.origin) && c.floors.includes(ride.destination)).map((c) => c.id);
}

function onElevator(car) {
  const before = state.cars.get(car.id);
  state.cars.set(car.id, car);
  for (const a of carAlerts(car, before)) addAlert(a);
  if (before && before.mode !== car.mode) soon("audit", loadAudit, 300);
  renderCar(car.id);
  drawCar($("#picture"), state.site, state.geometry, car);
  drawPlaces();
}

async function loadRobots() {
  const robots = await state.api.get("/robots");
  state.robots = new Map(robots.map((r) => [r.id, r]));
  renderRobots();
  drawPlaces();
}

async function loadWaits() {
  state.waits = await state.api.get("/stats/waits");
  renderWaits();
}

function addAlert(alert) {
  if (state.alerts.some((a) => a.key === alert.key)) return;
  state.alerts.unshift({ ...alert, at: alert.at || new Date().toISOString() });
  state.alerts = state.alerts.slice(0, 100);
  renderAlerts();
}

// ------------------------------------------------------------------ rendering

function renderAll() {
  for (const id of state.cars.keys()) {
    renderCar(id);
    drawCar($("#picture"), state.site, state.geometry, state.cars.get(id));
  }
  renderRides();
  renderWaits();
  renderAlerts();
}

function renderRides() {
  for (const id of state.cars.keys()) renderQueue(id);
  renderRobots();
  drawPlaces();
}

function drawPlaces() {
  if (!state.geometry) return;
  drawRobots($("#picture"), state.site, state.geometry, robotPlaces([...state.rides.values()], state.cars));
}

function renderAlerts() {
  $("#alert-count").textContent = state.alerts.length;
  $("#alerts").replaceChildren(...state.alerts.map((a) =>
    h("li", { class: `alert alert-${a.kind}`, dataset: { kind: a.kind } }, h("time", {}, time(a.at)), " ", a.text)));
}

// The car's card: its state is redrawn on every change; its controls are made once, so that
// a change of the car never takes away a mode being chosen or a reason being typed.
function renderCar(id) {
  const car = state.cars.get(id);
  let card = document.getElementById(`car-${id}`);
  if (!card) {
    const why = canAct() ? null : "a viewer cannot change anything";
    const modeSelect = h("select", { id: `mode-${id}`, "aria-label": `new mode of ${id}`, disabled: !canAct() },
      ...["normal", "out_of_service", "fire", "operator_hold"].map((m) => h("option", { value: m, selected: m === car.mode }, m)));
    const reason = h("input", { id: `reason-${id}`, "aria-label": `reason for ${id}'s mode`, placeholder: "reason", maxlength: 300, disabled: !canAct() });
    card = h("article", { id: `car-${id}`, class: "card car-card", dataset: { car: id } },
      h("div", { class: "state" }),
      h("div", { class: "actions" }, modeSelect, reason,
        h("button", { type: "button", class: "set-mode", disabled: !canAct(), title: why, onclick: () => setMode(id, modeSelect.value, reason.value) }, "Set mode"),
        h("button", { type: "button", class: "release", disabled: true, title: why, onclick: () => releaseHolds(id) }, "Release door hold")));
    $("#cars").append(card);
  }
  const sure = car.floor.confidence >= 0.99;
  const holds = car.holds.map((hd) => h("li", {}, `${short(hd.ride_id)}: `, h("span", { class: "countdown", dataset: { until: hd.expires_at } }, `${secondsLeft(hd.expires_at).toFixed(0)} s`)));
  card.dataset.mode = car.mode;
  card.dataset.health = car.health;
  card.querySelector(".release").disabled = !canAct() || !car.door_held;
  card.querySelector(".state").replaceChildren(
    h("h3", {}, id, " ", h("span", { class: `badge mode-${car.mode}` }, car.mode), " ", h("span", { class: `badge health-${car.health}` }, car.health)),
    h("dl", {},
      h("dt", {}, "Mode"), h("dd", { class: "mode" }, car.mode, car.mode_reason ? ` (${car.mode_reason})` : ""),
      h("dt", {}, "Floor"), h("dd", { class: "floor", dataset: { sure: sure ? "yes" : "no" } }, `${car.floor.value ?? "?"} (${Math.round(car.floor.confidence * 100)} % ${car.floor.source}${sure ? "" : ", not sure"})`),
      h("dt", {}, "Going"), h("dd", {}, `${car.phase}, ${car.motion}${car.plan.length ? ` → ${car.plan[0].floor}` : ""}`),
      h("dt", {}, "Door"), h("dd", { class: "door-state" }, car.door, car.door_held ? " (held)" : ""),
      h("dt", {}, "Buttons"), h("dd", {}, car.pressed_floors.join(", ") || "none"),
      h("dt", {}, "Holds"), h("dd", {}, holds.length ? h("ul", { class: "holds" }, holds) : "none"),
      h("dt", {}, "Device"), h("dd", {}, `${car.adapter}, ${car.health}`)),
  );
}

function rideRow(ride, rank) {
  const cancel = h("button", {
    type: "button", class: "small cancel", disabled: !canAct() || !CANCELLABLE.has(ride.state),
    title: canAct() ? null : "a viewer cannot change anything",
    "aria-label": `cancel ride ${short(ride.id)} of ${ride.robot_id}`,
    onclick: () => cancelRide(ride),
  }, "Cancel");
  const age = Math.round((Date.now() - Date.parse(ride.created_at)) / 1000);
  return h("li", { class: "ride", dataset: { ride: ride.id, state: ride.state } },
    rank === undefined ? null : h("span", { class: "rank" }, `#${rank + 1} `),
    h("strong", {}, ride.robot_id), ` ${ride.origin} → ${ride.target} `, h("span", { class: `badge state-${ride.state}` }, ride.state),
    h("span", { class: "age", dataset: { since: ride.created_at } }, ` ${age} s`), " ", cancel);
}

function renderQueue(id) {
  const queue = state.queues.get(id);
  if (!queue) return;
  let card = document.getElementById(`queue-${id}`);
  if (!card) {
    card = h("article", { id: `queue-${id}`, class: "card", dataset: { queue: id } });
    $("#queues").append(card);
  }
  const live = (r) => state.rides.get(r.id) || r;
  const byId = new Map(queue.rides.map((r) => [r.id, live(r)]));
  const name = (rideId) => (byId.get(rideId) || state.rides.get(rideId) || { robot_id: short(rideId) }).robot_id;
  const shared = queue.rides.length > 1;
  const waiting = queue.waiting.map(live).filter((r) => !TERMINAL.has(r.state) && !r.elevator_id);
  // a keyboard user's focus on a ride's button stays there across the redraw
  const focused = card.contains(document.activeElement) ? document.activeElement.closest("[data-ride]") : null;
  card.replaceChildren(
    h("h3", {}, `${id}: stop plan`, shared ? h("span", { class: "badge shared" }, `shared by ${queue.rides.length}`) : null),
    queue.plan.length
      ? h("ol", { class: "plan" }, queue.plan.map((s) => h("li", { dataset: { floor: s.floor } },
          h("strong", {}, `floor ${s.floor}`),
          s.pickups.length ? ` boards: ${s.pickups.map(name).join(", ")}` : "",
          s.dropoffs.length ? ` leaves: ${s.dropoffs.map(name).join(", ")}` : "")))
      : h("p", { class: "empty" }, "no stops planned"),
    h("h4", {}, "Rides in this car's plan"),
    h("ul", { class: "rides" }, [...byId.values()].map((r) => rideRow(r))),
    h("h4", {}, "Waiting for a car (in rank order)"),
    waiting.length ? h("ol", { class: "rides waiting" }, waiting.map((r, i) => rideRow(r, i))) : h("p", { class: "empty" }, "none"),
  );
  if (focused) card.querySelector(`[data-ride="${CSS.escape(focused.dataset.ride)}"] button`)?.focus();
}

function renderRobots() {
  const rows = [...state.robots.values()].map((robot) => {
    const ride = [...state.rides.values()].find((r) => r.robot_id === robot.id && !TERMINAL.has(r.state)) || robot.active_ride;
    const places = robotPlaces(ride ? [ride] : [], state.cars);
    const floor = places.length ? (places[0].inside ? `in ${places[0].car} (${places[0].floor})` : places[0].floor) : "–";
    return h("tr", { dataset: { robot: robot.id } },
      h("th", { scope: "row" }, robot.id),
      h("td", {}, floor),
      h("td", {}, ride ? `${short(ride.id)} ${ride.origin} → ${ride.target}` : "none"),
      h("td", {}, ride ? stepOf(ride) : "–"),
      h("td", {}, robot.lease_expires_at ? h("span", { class: "countdown", dataset: { until: robot.lease_expires_at, robot: robot.id, riding: ride ? "yes" : "" } }, `${secondsLeft(robot.lease_expires_at).toFixed(0)} s`) : "–"));
  });
  $("#robots tbody").replaceChildren(...rows);
}

function renderWaits() {
  drawWaits($("#waits-chart"), state.waits, state.site.elevators.map((c) => c.id));
}

// countdowns and ages tick in the page; a lease that runs out while its robot has a ride is
// re-read once (heartbeats renew leases without events), never again for the same end
const leasesChecked = new Set();
setInterval(() => {
  const now = Date.now();
  for (const node of document.querySelectorAll(".countdown")) {
    const left = secondsLeft(node.dataset.until, now);
    node.textContent = `${left.toFixed(0)} s`;
    node.classList.toggle("low", left < 3);
    const key = `${node.dataset.robot}@${node.dataset.until}`;
    if (left === 0 && node.dataset.riding && !leasesChecked.has(key)) {
      leasesChecked.add(key);
      soon("robots", loadRobots, 1000);
    }
  }
  for (const node of document.querySelectorAll(".age")) node.textContent = ` ${Math.round((now - Date.parse(node.dataset.since)) / 1000)} s`;
}, 1000);

// ------------------------------------------------------------------ history and audit

async function loadHistory(event) {
  if (event) event.preventDefault();
  const form = new FormData($("#history-form"));
  const query = new URLSearchParams({ limit: "100" });
  for (const key of ["robot_id", "elevator_id", "state"]) if (form.get(key)) query.set(key, form.get(key));
  for (const key of ["since", "until"]) if (form.get(key)) query.set(key, new Date(form.get(key)).toISOString());
  try {
    const rides = await state.api.get(`/rides?${query}`);
    $("#history tbody").replaceChildren(...rides.map((r) => h("tr", { dataset: { ride: r.id } },
      h("td", {}, stamp(r.created_at)), h("td", {}, r.robot_id), h("td", {}, `${r.origin} → ${r.destination}`),
      h("td", {}, r.elevator_id || "–"), h("td", {}, h("span", { class: `badge state-${r.state}` }, r.state), r.failure_reason ? ` ${r.failure_reason}` : ""),
      h("td", {}, h("button", { type: "button", class: "small", onclick: () => showTimeline(r.id), "aria-label": `timeline of ride ${short(r.id)}` }, "Timeline")))));
  } catch (error) {
    showResult(`history: ${error.message}`, false);
  }
}

async function showTimeline(rideId) {
  const ride = await state.api.get(`/rides/${encodeURIComponent(rideId)}`);
  $("#timeline").replaceChildren(
    h("h3", { tabindex: "-1" }, `Ride ${short(ride.id)}: ${ride.robot_id}, ${ride.origin} → ${ride.destination}`),
    h("ol", {}, ride.history.map((t) => h("li", { dataset: { event: t.event || "created" } },
      h("time", {}, time(t.at)), ` ${t.from_state || "–"} → `, h("strong", {}, t.to_state), ` (${t.event || "created"}) by ${t.actor}: ${t.cause}`))));
  $("#timeline h3").focus();
}

async function loadAudit() {
  const entries = await state.api.get("/audit?limit=50");
  $("#audit tbody").replaceChildren(...entries.map((a) => h("tr", { dataset: { action: a.action, target: a.target } },
    h("td", {}, stamp(a.at)), h("td", {}, a.actor), h("td", {}, a.action), h("td", {}, a.target),
    h("td", { class: "detail" }, JSON.stringify(a.detail)))));
}

// ------------------------------------------------------------------ operator actions

function confirmAction(text) {
  const dialog = $("#confirm");
  $("#confirm-text").textContent = text;
  dialog.returnValue = "";
  dialog.showModal();
  $("#confirm-ok").focus();
  return new Promise((resolve) => dialog.addEventListener("close", () => resolve(dialog.returnValue === "ok"), { once: true }));
}

function showResult(text, ok) {
  const node = $("#result");
  node.textContent = text;
  node.dataset.ok = ok ? "yes" : "no";
}

async function act(question, done, call) {
  if (!(await confirmAction(question))) return showResult("nothing changed", true);
  try {
    const answer = await call();
    showResult(done(answer), true);
  } catch (error) {
    showResult(`refused: ${error.message}`, false);
  }
  await loadAudit();
}

const setMode = (id, mode, reason) => act(
  `Put ${id} in mode ${mode}${reason ? ` (${reason})` : ""}?`,
  (car) => `${id} is now ${car.mode}`,
  () => state.api.put(`/elevators/${encodeURIComponent(id)}/mode`, { mode, reason }).then((car) => { onElevator(car); return car; }));

const releaseHolds = (id) => act(
  `Release ${id}'s door hold? A robot that has not entered yet loses its ride.`,
  (car) => `${id}'s door is released${car.door_held ? " (still held)" : ""}`,
  () => state.api.post(`/elevators/${encodeURIComponent(id)}/holds/release`).then((car) => { onElevator(car); return car; }));

const cancelRide = (ride) => act(
  `Cancel the ride of ${ride.robot_id} (${ride.origin} → ${ride.destination})?`,
  (r) => `ride ${short(r.id)} of ${r.robot_id} is ${r.state}`,
  () => state.api.post(`/rides/${encodeURIComponent(ride.id)}/cancel`, { reason: `cancelled by ${state.me.subject}` }).then((r) => { onRide(r); return r; }));

// ------------------------------------------------------------------ start

async function start() {
  $("#login-form").addEventListener("submit", async (event) => {
    event.preventDefault();
    $("#login-error").textContent = "";
    try {
      await login($("#token").value.trim());
      $("#token").value = "";
    } catch (error) {
      $("#login-error").textContent = error.status === 401 ? "unknown or revoked token" : error.message;
    }
  });
  $("#logout").addEventListener("click", logout);
  $("#history-form").addEventListener("submit", loadHistory);
  $("#alerts-clear").addEventListener("click", () => { state.alerts = []; renderAlerts(); });
  const saved = sessionStorage.getItem(TOKEN_KEY);
  if (saved) {
    try { await login(saved); } catch (error) { sessionStorage.removeItem(TOKEN_KEY); $("#login-error").textContent = error.message; }
  }
  document.body.dataset.ready = "yes";
}

start();
