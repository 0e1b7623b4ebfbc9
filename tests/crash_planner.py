"""A planner that kills its worker process while a marker file sits in the map's folder."""
import os

from mapexrl.planners import NearestFrontier


class CrashIfMarked(NearestFrontier):
    name = "crash_if_marked"

    def choose(self, decision):
        if os.path.exists(os.path.join(decision.sim.map.source, "CRASH")):
            os._exit(3)
        return super().choose(decision)
