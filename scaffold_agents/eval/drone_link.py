"""A simulated Crazyflie link for the harness: cflib's own packet builders into the emulated firmware.

The robot node talks to its drone through the :class:`~scaffold_agents.robot.node.DroneLink`
calls. Here each call is made by cflib's ``Commander``, ``Extpos`` and
``Supervisor`` classes themselves, given an object with ``send_packet``: the
very CRTP packets ``CrazyflieLink`` would put on the radio (or the UDP driver)
are handed to :meth:`scaffold_agents.sim.firmware.Crazyflie.handle` at the
current simulated time. The firmware's replies (and its log stream) are not
needed by the node: battery, connection and the onboard estimate come from the firmware directly.

Not emulated: the radio's own latency (sub-millisecond over the simulated
lab's UDP) and the link-configuration parameters ``CrazyflieLink.configure_for_mocap``
writes (the emulated firmware has one estimator and accepts them as no-ops).
"""

from __future__ import annotations

from dataclasses import dataclass

from cflib.crazyflie.commander import Commander
from cflib.crazyflie.extpos import Extpos
from cflib.crazyflie.localization import Localization
from cflib.crazyflie.supervisor import Supervisor

from scaffold_agents.sim import crtp
from scaffold_agents.sim.firmware import PROTOCOL_VERSION, Crazyflie


@dataclass
class SimLinkHealth:
    connected: bool
    battery_v: float
    link_quality: float
    estimate_z: float | None = None  # the onboard estimate's height


class _Platform:
    def get_protocol_version(self) -> int:
        return PROTOCOL_VERSION


class _PacketPort:
    """What cflib's senders need from a ``Crazyflie``: ``send_packet`` (and callbacks we ignore)."""

    def __init__(self, firmware: Crazyflie, clock) -> None:
        self.firmware = firmware
        self.clock = clock
        self.platform = _Platform()
        self.packets = 0
        self.refused = 0
        self.loc = Localization(self)  # what cflib's Extpos sends through

    def send_packet(self, pk) -> None:
        packet = crtp.Packet(pk.port, pk.channel, bytes(pk.data))
        self.packets += 1
        _, well_formed = self.firmware.handle(packet, self.clock.now())
        if not well_formed:
            self.refused += 1

    def add_port_callback(self, port, callback) -> None:
        pass

    def is_called_by_incoming_handler_thread(self) -> bool:
        return False


class SimDroneLink:
    """The node's drone link onto one emulated firmware, through cflib's packet builders."""

    def __init__(self, firmware: Crazyflie, clock) -> None:
        self.firmware = firmware
        self.port = _PacketPort(firmware, clock)
        self.commander = Commander(self.port)
        self.extpos = Extpos(self.port)
        self.supervisor = Supervisor(self.port)

    def send_setpoint(self, roll_deg: float, pitch_deg: float, yawrate_dps: float, thrust_pwm: int) -> bool:
        self.commander.send_setpoint(roll_deg, pitch_deg, yawrate_dps, int(thrust_pwm))
        return True

    def send_position_setpoint(self, x: float, y: float, z: float, yaw_deg: float) -> bool:
        self.commander.send_position_setpoint(x, y, z, yaw_deg)
        return True

    def send_extpose(self, position, quaternion_xyzw) -> bool:
        x, y, z = position
        qx, qy, qz, qw = quaternion_xyzw
        self.extpos.send_extpose(x, y, z, qx, qy, qz, qw)
        return True

    def send_stop(self) -> bool:
        self.commander.send_stop_setpoint()
        return True

    def emergency_stop(self) -> bool:
        self.supervisor.send_emergency_stop()
        return True

    def health(self) -> SimLinkHealth:
        fw = self.firmware
        return SimLinkHealth(connected=fw.powered, battery_v=float(fw.battery.voltage), link_quality=1.0,
                             estimate_z=float(fw.drones.estimator.position[fw.index, 2]))
