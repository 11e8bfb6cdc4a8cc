"""Background tasks, kept and stopped for sure (`Supervisor`, `cancel_and_wait`), and the one
control `Clock` (monotonic, scaled by a speedup in simulation).

Shared by the broker, the elevator adapters and the robot agent; imports nothing else of ours.
"""

from fleet_tasks._cancel import cancel_and_wait
from fleet_tasks.clock import Clock
from fleet_tasks.supervisor import Supervisor, TaskState, TaskStatus

__all__ = ["Clock", "Supervisor", "TaskState", "TaskStatus", "cancel_and_wait"]
