"""The emulated Crazyflie firmware, one module per CRTP service (as cflib's ``cflib.crazyflie``).

=========================  ==========================================================
``crazyflie``              :class:`Crazyflie`: state, boot, the 100 Hz loop, dispatch
``link``                   LINKCTRL 0xF and null packets (power switch)
``platformservice``        PLATFORM 0xD: versions, legacy arming
``console``                CONSOLE 0x0: text to the client
``log``                    LOG 0x5: TOC, blocks, periodic data
``param``                  PARAM 0x2: TOC, read, write, set by name, defaults
``mem``                    MEM 0x4: the trajectory memory
``commander``              COMMANDER 0x3, COMMANDER_GENERIC 0x7, setpoint priorities
``high_level_commander``   SETPOINT_HL 0x8
``localization``           LOCALIZATION 0x6: extpos, extpose, legacy e-stop
``supervisor``             SUPERVISOR 0x9: state bits, arm, recover, e-stop
=========================  ==========================================================

The numbers on the wire are cflib's named constants where cflib 0.1.34 has them, and named
here where it has not.
"""

from scaffold_agents.sim.firmware.commander import Commander
from scaffold_agents.sim.firmware.crazyflie import CONTROL_RATE_HZ, Crazyflie
from scaffold_agents.sim.firmware.log import LogBlock
from scaffold_agents.sim.firmware.platformservice import PROTOCOL_VERSION
from scaffold_agents.sim.toc import PARAM_FORMATS

__all__ = ["CONTROL_RATE_HZ", "Crazyflie", "Commander", "LogBlock", "PARAM_FORMATS", "PROTOCOL_VERSION"]
