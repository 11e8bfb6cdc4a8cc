# Floors 1-3 of the paper building (Palacin et al. 2023): simulation geometry, map frame, metres.
# Format: docs/maps.md. A corridor along x (0..30, y 0..3); its north wall (y 3.00..3.05) has the
# openings of elevators E2 (x 12.55..13.45) and E1 (x 15.55..16.45), whose cars (1.4 x 1.4 m) are
# north of it, and the door of LAB2; the south wall has the doors of the office, the seminar room
# and LAB1. Part of the office and LAB1 fronts is glass, which the laser does not see.
# Elevator doors are not drawn: they come from the site's waypoints (robot_agent.elevator_geometry).
format: fleet-elevator-broker/geometry
version: 1
frame: map
walls:
  # corridor ends
  - {name: corridor-west, points: [[0, 0], [0, 3.05]]}
  - {name: corridor-east, points: [[30, 0], [30, 3.05]]}
  # south wall (y = 0), corridor side, with doors and glass
  - {name: south-1, points: [[0, 0], [3.5, 0]]}
  - {name: south-2, points: [[4.5, 0], [5.0, 0]]}
  - {name: office-glass, kind: glass, points: [[5.0, 0], [6.8, 0]]}
  - {name: south-3, points: [[6.8, 0], [9.5, 0]]}
  - {name: south-4, points: [[10.5, 0], [21.5, 0]]}
  - {name: south-5, points: [[22.5, 0], [24.0, 0]]}
  - {name: lab1-glass, kind: glass, points: [[24.0, 0], [27.0, 0]]}
  - {name: south-6, points: [[27.0, 0], [30, 0]]}
  # pilasters on the south wall (0.30 x 0.15 m): features along the corridor
  - {name: pilaster-8, points: [[7.85, 0], [7.85, 0.15], [8.15, 0.15], [8.15, 0]]}
  - {name: pilaster-14, points: [[14.35, 0], [14.35, 0.15], [14.65, 0.15], [14.65, 0]]}
  - {name: pilaster-19, points: [[19.35, 0], [19.35, 0.15], [19.65, 0.15], [19.65, 0]]}
  - {name: pilaster-28, points: [[28.35, 0], [28.35, 0.15], [28.65, 0.15], [28.65, 0]]}
  # north wall (y 3.00..3.05): pieces between the E2, E1 and LAB2 openings, with their jambs
  - {name: north-1, points: [[0, 3.0], [12.55, 3.0], [12.55, 3.05], [0, 3.05]]}
  - {name: north-2, points: [[13.45, 3.05], [13.45, 3.0], [15.55, 3.0], [15.55, 3.05], [13.45, 3.05]]}
  - {name: north-3, points: [[16.45, 3.05], [16.45, 3.0], [25.5, 3.0], [25.5, 3.05], [16.45, 3.05]]}
  - {name: north-4, points: [[26.5, 3.05], [26.5, 3.0], [30, 3.0], [30, 3.05]]}
  # elevator cars, 1.4 x 1.4 m centred on the inside waypoints (13.0, 3.75) and (16.0, 3.75)
  - {name: car-E2, points: [[12.3, 3.05], [12.3, 4.45], [13.7, 4.45], [13.7, 3.05]]}
  - {name: car-E1, points: [[15.3, 3.05], [15.3, 4.45], [16.7, 4.45], [16.7, 3.05]]}
  # office (door x 3.5..4.5), with a cabinet
  - {name: office, points: [[1, 0], [1, -5], [7, -5], [7, 0]]}
  - {name: office-cabinet, points: [[1.5, -4.8], [1.5, -4.2], [2.5, -4.2], [2.5, -4.8], [1.5, -4.8]]}
  # seminar room (door x 9.5..10.5)
  - {name: seminar, points: [[8, 0], [8, -6], [19, -6], [19, 0]]}
  # LAB1 (door x 21.5..22.5), with a bench
  - {name: lab1, points: [[20, 0], [20, -5], [28, -5], [28, 0]]}
  - {name: lab1-bench, points: [[23, -4.0], [26, -4.0], [26, -3.4], [23, -3.4], [23, -4.0]]}
  # LAB2, north of the corridor (door x 25.5..26.5), with a bench
  - {name: lab2, points: [[23, 3.05], [23, 8], [29, 8], [29, 3.05]]}
  - {name: lab2-bench, points: [[27.5, 6], [28.5, 6], [28.5, 7.5], [27.5, 7.5], [27.5, 6]]}
# the map survey, driven with the elevator doors open (as the paper's map, Figures 8-10)
survey_path:
  [[1.0, 1.5], [4.0, 1.5], [4.0, -2.5], [4.0, 1.5], [10.0, 1.5], [10.0, -3.0], [10.0, 1.5],
   [22.0, 1.5], [22.0, -2.5], [22.0, 1.5], [26.0, 1.5], [26.0, 5.5], [26.0, 1.5], [29.0, 1.5]]
