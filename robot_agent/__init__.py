"""The robot side of the fleet elevator broker: perception for taking an elevator.

- `robot_agent.pointmap`: point-cloud floor maps (format, voxel filter, maps from scans);
- `robot_agent.nearest`, `robot_agent.icp`: ICP localisation against a map (paper eq. (3));
- `robot_agent.elevator_geometry`, `robot_agent.door_state`: door rectangles, door state,
  car occupancy (paper Sections 2.4, 4.2);
- `robot_agent.geometry`, `robot_agent.lidar_sim`, `robot_agent.survey`: floor geometry and a
  simulated Hokuyo UTM-30LX;
- `robot_agent.eval_door`, `robot_agent.eval_radish`, `robot_agent.reports`: the evaluations;
- `robot_agent.cli`: the ``maps`` and ``evaluate`` sub-commands of ``elevator-broker``.

Errors derive from `robot_agent.errors.RobotAgentError`. Importing this package does nothing.
"""
