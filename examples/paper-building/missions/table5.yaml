# A mission like the paper's Table 5 (Palacín et al. 2023): the robot starts in the office of
# floor 0, rides to floor 2 and goes to LAB1, then back down to the office. Only E1 has the
# button device, so every ride is in E1. Format: docs/missions.md.
format: fleet-elevator-broker/mission
version: 1
robot: R1
steps:
  - start_at: {floor: "0", waypoint: WP-OFFICE}
  - move_to: {waypoint: WP-LAB1, floor: "2"}   # drive to E1's hall, ride 0 -> 2, drive to LAB1
  - wait: 10                                   # work at the lab bench
  - move_to: {waypoint: WP-OFFICE, floor: "0"} # and back
