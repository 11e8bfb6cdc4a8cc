# Floors -1 and 0 of the paper building: simulation geometry, map frame, metres (docs/maps.md).
# The elevator hall (x 11..19) is identical to geometry/typical.yaml: same corridor, north wall,
# elevator openings and cars, same south wall and pilaster. Away from the hall the floor differs:
# no LAB rooms; a cafeteria instead of the seminar room; an entrance lobby with a glass facade
# in place of LAB1; the north wall is solid east of E1.
format: fleet-elevator-broker/geometry
version: 1
frame: map
walls:
  - {name: corridor-west, points: [[0, 0], [0, 3.05]]}
  - {name: corridor-east, points: [[30, 0], [30, 3.05]]}
  # south wall: office door x 3.5..4.5, cafeteria door x 9.0..10.0, lobby opening x 21..27
  - {name: south-1, points: [[0, 0], [3.5, 0]]}
  - {name: south-2, points: [[4.5, 0], [9.0, 0]]}
  - {name: south-3, points: [[10.0, 0], [21.0, 0]]}
  - {name: south-4, points: [[27.0, 0], [30, 0]]}
  - {name: pilaster-14, points: [[14.35, 0], [14.35, 0.15], [14.65, 0.15], [14.65, 0]]}
  - {name: pilaster-6, points: [[5.85, 0], [5.85, 0.15], [6.15, 0.15], [6.15, 0]]}
  # north wall, solid east of E1
  - {name: north-1, points: [[0, 3.0], [12.55, 3.0], [12.55, 3.05], [0, 3.05]]}
  - {name: north-2, points: [[13.45, 3.05], [13.45, 3.0], [15.55, 3.0], [15.55, 3.05], [13.45, 3.05]]}
  - {name: north-3, points: [[16.45, 3.05], [16.45, 3.0], [30, 3.0], [30, 3.05]]}
  - {name: car-E2, points: [[12.3, 3.05], [12.3, 4.45], [13.7, 4.45], [13.7, 3.05]]}
  - {name: car-E1, points: [[15.3, 3.05], [15.3, 4.45], [16.7, 4.45], [16.7, 3.05]]}
  # office (door x 3.5..4.5), smaller than upstairs
  - {name: office, points: [[1, 0], [1, -4], [7, -4], [7, 0]]}
  - {name: office-desk, points: [[5.5, -3.5], [6.5, -3.5], [6.5, -2.9], [5.5, -2.9], [5.5, -3.5]]}
  # cafeteria with two square columns
  - {name: cafeteria, points: [[8, 0], [8, -7], [20, -7], [20, 0]]}
  - {name: column-1, points: [[12, -3], [12.4, -3], [12.4, -2.6], [12, -2.6], [12, -3]]}
  - {name: column-2, points: [[16, -3], [16.4, -3], [16.4, -2.6], [16, -2.6], [16, -3]]}
  # entrance lobby: glass facade at y = -8 with a wall return at each end
  - {name: lobby-west, points: [[21, 0], [21, -8], [22, -8]]}
  - {name: lobby-facade, kind: glass, points: [[22, -8], [29, -8]]}
  - {name: lobby-east, points: [[29, -8], [30, -8], [30, 0], [27, 0]]}
  - {name: lobby-counter, points: [[27.5, -3], [29.5, -3], [29.5, -2.4], [27.5, -2.4]]}
survey_path:
  [[1.0, 1.5], [4.0, 1.5], [4.0, -2.0], [4.0, 1.5], [9.5, 1.5], [9.5, -3.5], [14.0, -5.0],
   [9.5, -3.5], [9.5, 1.5], [24.0, 1.5], [24.0, -5.0], [24.0, 1.5], [29.0, 1.5]]
