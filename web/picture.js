// Pictures drawn by hand in SVG: the building to scale (floors from their elevations, one shaft
// per car, cars moving, doors opening, robots where they are) and the waits chart.

const NS = "http://www.w3.org/2000/svg";
const PX_PER_M = 22; // vertical scale: metres of the site file to pixels
const SHAFT_W = 70;
const HALL_W = 90;
const LABEL_W = 46;

function el(name, attrs = {}, text) {
  const node = document.createElementNS(NS, name);
  for (const [k, v] of Object.entries(attrs)) node.setAttribute(k, v);
  if (text !== undefined) node.textContent = text;
  return node;
}

// The layout of the building: where each floor's level is (y, px) and its storey height.
export function layout(site) {
  const floors = site.floors; // bottom to top
  const gaps = floors.slice(1).map((f, i) => f.elevation - floors[i].elevation);
  const top = gaps.length ? gaps[gaps.length - 1] : 3;
  const lowest = floors[0].elevation;
  const highest = floors[floors.length - 1].elevation + top;
  const height = (highest - lowest) * PX_PER_M + 20;
  const level = {};
  floors.forEach((f, i) => {
    level[f.name] = {
      y: 10 + (highest - f.elevation) * PX_PER_M, // the floor line
      storey: (i < gaps.length ? gaps[i] : top) * PX_PER_M,
    };
  });
  const width = LABEL_W + site.elevators.length * (SHAFT_W + HALL_W) + 10;
  return { level, height, width };
}

export function drawBuilding(root, site) {
  const { level, height, width } = layout(site);
  const svg = el("svg", { viewBox: `0 0 ${width} ${height}`, class: "building-svg" });
  for (const f of site.floors) {
    const { y, storey } = level[f.name];
    svg.append(el("line", { x1: LABEL_W - 6, x2: width, y1: y, y2: y, class: "floor-line" }));
    svg.append(el("text", { x: 4, y: y - storey / 2 + 5, class: "floor-label" }, f.name));
  }
  site.elevators.forEach((car, i) => {
    const x = LABEL_W + i * (SHAFT_W + HALL_W);
    const served = car.floors.map((name) => level[name]).filter(Boolean);
    const top = Math.min(...served.map((l) => l.y - l.storey));
    const bottom = Math.max(...served.map((l) => l.y));
    const g = el("g", { "data-shaft": car.id });
    g.append(el("rect", { x, y: top, width: SHAFT_W, height: bottom - top, class: "shaft" }));
    g.append(el("text", { x: x + SHAFT_W / 2, y: height - 2, class: "shaft-label" }, car.id));
    const body = el("g", { class: "car", "data-car": car.id, style: "transform: translateY(0px)" });
    const h = Math.min(...served.map((l) => l.storey)) - 6;
    body.append(el("rect", { x: x + 6, y: 0, width: SHAFT_W - 12, height: h, class: "car-box" }));
    body.append(el("rect", { x: x + 10, y: 4, width: (SHAFT_W - 20) / 2, height: h - 8, class: "door door-left" }));
    body.append(el("rect", { x: x + SHAFT_W / 2, y: 4, width: (SHAFT_W - 20) / 2, height: h - 8, class: "door door-right" }));
    body.append(el("text", { x: x + SHAFT_W / 2, y: h / 2 + 5, class: "car-text" }, ""));
    g.append(body);
    g.append(el("g", { class: "robots", "data-robots-of": car.id }));
    svg.append(g);
  });
  root.replaceChildren(svg);
  return { level, height, width };
}

// Move a car to its floor estimate and draw its door, mode and confidence.
export function drawCar(root, site, geometry, view) {
  const body = root.querySelector(`g.car[data-car="${CSS.escape(view.id)}"]`);
  if (!body) return;
  const box = body.querySelector(".car-box");
  const h = Number(box.getAttribute("height"));
  const where = geometry.level[view.floor.value];
  const y = where ? where.y - h - 3 : geometry.height - h - 20;
  if (body.dataset.placed) {
    body.style.transform = `translateY(${y}px)`; // the CSS transition moves it there
  } else { // the first time, put it there at once
    body.style.transition = "none";
    body.style.transform = `translateY(${y}px)`;
    body.getBoundingClientRect();
    body.style.transition = "";
    body.dataset.placed = "yes";
  }
  body.dataset.door = view.door;
  body.dataset.mode = view.mode;
  body.dataset.health = view.health;
  body.dataset.sure = view.floor.confidence >= 0.99 ? "yes" : "no";
  // each door panel slides to its side (shrinks towards its outer edge)
  const open = view.door === "open" || view.door === "opening";
  for (const door of body.querySelectorAll(".door")) door.style.transform = open ? "scaleX(0.12)" : "none";
  body.querySelector(".car-text").textContent = view.door_held ? "held" : "";
}

// Robots: in the car they ride (inside its box), or in the hall of the floor they wait at.
export function drawRobots(root, site, geometry, places) {
  site.elevators.forEach((car, i) => {
    const group = root.querySelector(`g[data-robots-of="${CSS.escape(car.id)}"]`);
    if (!group) return;
    group.replaceChildren();
    const x0 = LABEL_W + i * (SHAFT_W + HALL_W);
    const mine = places.filter((p) => p.car === car.id);
    const count = {};
    for (const p of mine) {
      const where = geometry.level[p.floor];
      if (!where) continue;
      const key = `${p.inside}:${p.floor}`;
      const n = (count[key] = (count[key] || 0) + 1) - 1;
      // several robots at one place: side by side, their names above and below in turn
      const cx = p.inside ? x0 + 16 + (n % 3) * 19 : x0 + SHAFT_W + 14 + (n % 4) * 19;
      const cy = p.inside ? where.y - 14 : where.y - 10;
      const dot = el("g", { class: `robot ${p.inside ? "inside" : "hall"}`, "data-robot": p.robot });
      dot.append(el("circle", { cx, cy, r: 8 }));
      dot.append(el("title", {}, `${p.robot}: ${p.step}`));
      const labelY = n % 2 ? cy + 21 : cy - 11;
      dot.append(el("text", { x: cx, y: labelY, class: "robot-label" }, p.robot));
      group.append(dot);
    }
  });
}

// Waits per car over the last hour: one line of dots per car, time across, seconds up.
export function drawWaits(root, waits, cars, now = Date.now()) {
  const width = 420;
  const height = 150;
  const left = 38;
  const bottom = 22;
  const hour = 3600 * 1000;
  const recent = waits.filter((w) => now - Date.parse(w.boarded_at) <= hour);
  const top = Math.max(30, ...recent.map((w) => w.wait_s));
  const ceiling = Math.ceil(top / 30) * 30;
  const svg = el("svg", { viewBox: `0 0 ${width} ${height}`, class: "waits-svg" });
  const x = (t) => left + ((t - (now - hour)) / hour) * (width - left - 8);
  const y = (s) => height - bottom - (s / ceiling) * (height - bottom - 10);
  for (const s of [0, ceiling / 2, ceiling]) {
    svg.append(el("line", { x1: left, x2: width - 8, y1: y(s), y2: y(s), class: "grid" }));
    svg.append(el("text", { x: left - 4, y: y(s) + 4, class: "axis", "text-anchor": "end" }, `${Math.round(s)} s`));
  }
  for (const [label, t, anchor] of [["−60 min", now - hour, "start"], ["−30", now - hour / 2, "middle"], ["now", now, "end"]]) {
    svg.append(el("text", { x: x(t), y: height - 6, class: "axis", "text-anchor": anchor }, label));
  }
  const legend = [];
  cars.forEach((car, i) => {
    const points = recent.filter((w) => w.elevator_id === car).map((w) => [x(Date.parse(w.boarded_at)), y(w.wait_s)]);
    const series = el("g", { class: `series series-${i % 4}`, "data-series": car });
    if (points.length > 1) series.append(el("polyline", { points: points.map((p) => p.join(",")).join(" ") }));
    for (const [px, py] of points) series.append(el("circle", { cx: px, cy: py, r: 3.5 }));
    svg.append(series);
    const avg = points.length ? recent.filter((w) => w.elevator_id === car).reduce((a, w) => a + w.wait_s, 0) / points.length : null;
    legend.push(`<li class="series-${i % 4}"><span class="swatch"></span>${car}: ${points.length} rides${avg === null ? "" : `, mean ${avg.toFixed(0)} s`}</li>`);
  });
  const list = document.createElement("ul");
  list.className = "legend";
  list.innerHTML = legend.join("");
  root.replaceChildren(svg, list);
}
