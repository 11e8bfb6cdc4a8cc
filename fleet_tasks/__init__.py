"""Background tasks, kept and stopped for sure: `Supervisor` and `cancel_and_wait`.

Shared by the broker, the elevator adapters and the robot agent; imports nothing else of ours.
"""

from fleet_tasks._cancel import cancel_and_wait
from fleet_tasks.supervisor import Supervisor, TaskState, TaskStatus

__all__ = ["Supervisor", "TaskState", "TaskStatus", "cancel_and_wait"]
