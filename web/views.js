// The page's pure logic: what the rides and cars it is told about mean for the operator
// (alerts, where each robot is, what it is doing). No DOM here.

export const TERMINAL = new Set(["completed", "cancelled", "failed", "expired"]);
export const CANCELLABLE = new Set(["requested", "queued", "assigned", "car_called", "boarding"]);
const IN_CAR = new Set(["riding", "arrived", "alighting"]);
const AT_HALL = new Set(["assigned", "car_called", "boarding"]);

const STEPS = {
  go_to_hall: "driving to the hall",
  wait_at_hall: "waiting at the hall",
  enter: "entering the car",
  stay_in_car: "riding",
  exit: "getting out",
  done: "done",
  abort: "gave up",
};

export function stepOf(ride) {
  return `${ride.state}: ${STEPS[ride.instruction] || ride.instruction}`;
}

// Alerts of a ride's change (`before`: what the page knew of it, or undefined).
export function alertsOf(ride, before) {
  if (before && before.state === ride.state) return [];
  const key = `ride:${ride.id}:${ride.state}`;
  if (ride.state === "failed") {
    return [{ kind: "failed", key, at: ride.updated_at, text: `${ride.robot_id}'s ride ${ride.origin} → ${ride.destination} failed: ${ride.failure_reason}` }];
  }
  if (ride.state === "expired") {
    return [{ kind: "expired", key, at: ride.updated_at, text: `${ride.robot_id}'s lease expired: its ride ${ride.origin} → ${ride.destination} ended${ride.elevator_id ? ` (${ride.elevator_id})` : ""}` }];
  }
  return [];
}

// Alerts of a car's change: a device degraded or unavailable, a car in fire or out of service.
export function carAlerts(car, before) {
  const found = [];
  const bad = car.adapter !== "none" && (car.health === "degraded" || car.health === "unavailable");
  if (bad && (!before || before.health !== car.health)) {
    found.push({ kind: "device", key: `device:${car.id}:${car.health}:${before ? Date.now() : "now"}`, text: `${car.id}'s device is ${car.health}` });
  }
  const serious = car.mode === "fire" || car.mode === "out_of_service";
  if (serious && (!before || before.mode !== car.mode)) {
    found.push({ kind: "mode", key: `mode:${car.id}:${car.mode}:${before ? Date.now() : "now"}`, text: `${car.id} is ${car.mode}${car.mode_reason ? ` (${car.mode_reason})` : ""}` });
  }
  return found;
}

// Where each robot with a ride is: {robot, car, floor, inside, step}. A robot in a car is at
// the car's floor estimate; one at the hall, at its origin beside its car (or the first car
// serving its floors); one on its way to the hall is not drawn.
export function robotPlaces(rides, cars) {
  const places = [];
  for (const ride of rides) {
    const step = stepOf(ride);
    if (IN_CAR.has(ride.state)) {
      const car = cars.get(ride.elevator_id);
      const floor = car && car.floor.value ? car.floor.value : ride.origin;
      places.push({ robot: ride.robot_id, car: ride.elevator_id, floor, inside: true, step });
    } else if (AT_HALL.has(ride.state) || (ride.robot_at_hall && !TERMINAL.has(ride.state))) {
      const car = ride.elevator_id || [...cars.values()].find((c) => c.floors.includes(ride.origin) && c.floors.includes(ride.destination))?.id;
      if (car) places.push({ robot: ride.robot_id, car, floor: ride.origin, inside: false, step });
    } else if (ride.state === "completed" && ride.elevator_id) {
      places.push({ robot: ride.robot_id, car: ride.elevator_id, floor: ride.target, inside: false, step });
    }
  }
  return places;
}
