# A demo patrol across floors: the two labs of floor 1, the lab upstairs, the hall of floor 3,
# and home to the office of floor 1; three rounds. Format: docs/missions.md.
format: fleet-elevator-broker/mission
version: 1
robot: R2
steps:
  - start_at: {floor: "1", waypoint: WP-OFFICE}
  - move_to: {waypoint: WP-LAB1}
  - move_to: {waypoint: WP-LAB2}
  - move_to: {waypoint: WP-LAB2, floor: "2"}
  - wait: 5
  - goto_floor: "3"                            # stop at the hall of floor 3
  - move_to: {waypoint: WP-OFFICE, floor: "1"}
  - repeat: 3
