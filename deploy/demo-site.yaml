# The example building (examples/paper-building/site.yaml) as docker-compose.yml runs it: the
# same site, its button device at the host of the `emulator` service (profile demo). A real
# site mounts its own site file and sets BROKER_SITE_FILE (docs/deploy.md).
# The building of Palacín et al. 2023 (Polytechnic School, University of Lleida), as a site file.
# Five floors, two elevators side by side on a corridor; only E1 has the add-on button device
# (Rubies et al. 2023), so only E1 can be taken by robots. Floors 1-3 are identical; floors 0
# and -1 differ away from the elevator hall, whose waypoints are the same on every floor.
# The format is described in docs/site-file.md. Map files are generated, not committed:
#   elevator-broker maps build --site examples/paper-building/site.yaml
name: paper-building

# waypoints of the elevator hall, identical on every floor (map frame, metres, radians)
x-hall: &hall
  WP-E1:  {x: 16.0, y: 1.8,  theta: 1.5707963}   # facing E1's door, centred
  WP-E1I: {x: 16.0, y: 3.75, theta: 1.5707963}   # inside E1's car, on the same line
  WP-E2:  {x: 13.0, y: 1.8,  theta: 1.5707963}
  WP-E2I: {x: 13.0, y: 3.75, theta: 1.5707963}

floors:
  - name: "-1"
    elevation: -3.5
    map: ../examples/paper-building/maps/ground.npz
    geometry: ../examples/paper-building/geometry/ground.yaml
    waypoints:
      <<: *hall
      WP-OFFICE: {x: 4.0, y: -2.5, theta: 1.5707963}
  - name: "0"
    elevation: 0.0
    map: ../examples/paper-building/maps/ground.npz
    geometry: ../examples/paper-building/geometry/ground.yaml
    waypoints:
      <<: *hall
      WP-OFFICE: {x: 4.0, y: -2.5, theta: 1.5707963}
  - &typical
    name: "1"
    elevation: 3.5
    map: ../examples/paper-building/maps/typical.npz
    geometry: ../examples/paper-building/geometry/typical.yaml
    waypoints:
      <<: *hall
      WP-OFFICE: {x: 4.0, y: -2.5, theta: 1.5707963}
      WP-LAB1: {x: 22.0, y: -2.5, theta: 1.5707963}
      WP-LAB2: {x: 26.0, y: 5.5, theta: -1.5707963}
  - {<<: *typical, name: "2", elevation: 7.0}
  - {<<: *typical, name: "3", elevation: 10.5}

elevators:
  - id: E1
    floors: ["-1", "0", "1", "2", "3"]
    capacity: {robots: 1, area_m2: 1.9}
    timing: {door_open_s: 2.5, door_close_s: 3.0, door_dwell_s: 4.0, speed_mps: 1.0, accel_mps2: 0.8}
    adapter: {type: tcp, host: emulator, port: 7101}
    feedback: false
    outside_waypoint: WP-E1
    inside_waypoint: WP-E1I
    door_width_m: 0.9
    car_width_m: 1.4
    car_depth_m: 1.4
  - id: E2
    floors: ["-1", "0", "1", "2", "3"]
    capacity: {robots: 1, area_m2: 1.9}
    adapter: {type: none}
    outside_waypoint: WP-E2
    inside_waypoint: WP-E2I
