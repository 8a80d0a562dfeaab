"""MAVLink as PX4 speaks it: the message set, PX4's mode numbers, constants.

pymavlink 2.4 generates ``MISSION_CURRENT``, ``MISSION_ACK`` and ``MISSION_COUNT``
without the MAVLink 2 extension fields PX4 fills in (``mission_id``/``fence_id``/
``rally_points_id`` and ``opaque_id``: the mission checksums). This module registers
extension-aware versions of those three messages with the pymavlink ``common``
dialect. Extension fields do not change a message's CRC_EXTRA, so the result is
wire-compatible with every peer, and peers that ignore the extensions still parse
the messages.

PX4 encodes its flight mode as ``custom_mode = main_mode << 16 | sub_mode << 24``
(:class:`Px4Mode`).
"""

from __future__ import annotations

import enum
import struct

from pymavlink.dialects.v20 import common as mavlink

__all__ = [
    "CAPABILITIES",
    "MissionAck",
    "MissionCount",
    "MissionCurrent",
    "Px4Mode",
    "mavlink",
    "new_codec",
]

MAV_STATE_STANDBY = mavlink.MAV_STATE_STANDBY
MAV_STATE_ACTIVE = mavlink.MAV_STATE_ACTIVE


class Px4Mode(enum.Enum):
    """PX4 flight modes as ``(main_mode, sub_mode)``."""

    MANUAL = (1, 0)
    ALTCTL = (2, 0)
    POSCTL = (3, 0)
    AUTO_READY = (4, 1)
    AUTO_TAKEOFF = (4, 2)
    AUTO_LOITER = (4, 3)
    AUTO_MISSION = (4, 4)
    AUTO_RTL = (4, 5)
    AUTO_LAND = (4, 6)
    ACRO = (5, 0)
    OFFBOARD = (6, 0)
    STABILIZED = (7, 0)

    @property
    def custom_mode(self) -> int:
        main, sub = self.value
        return (main << 16) | (sub << 24)

    @property
    def is_auto(self) -> bool:
        return self.value[0] == 4

    def base_mode(self, *, armed: bool) -> int:
        """HEARTBEAT ``base_mode`` as PX4 sends it (0x1d/0x9d in AUTO modes)."""
        flags = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.is_auto:
            flags |= (
                mavlink.MAV_MODE_FLAG_AUTO_ENABLED
                | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
                | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
            )
        elif self in (Px4Mode.POSCTL, Px4Mode.ALTCTL, Px4Mode.STABILIZED):
            flags |= (
                mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
            )
        elif self in (Px4Mode.MANUAL, Px4Mode.ACRO):
            flags |= mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
        if armed:
            flags |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
            if self is Px4Mode.OFFBOARD:
                flags |= mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED  # 0x91, as observed
        return flags

    @classmethod
    def from_numbers(cls, main: int, sub: int) -> Px4Mode | None:
        """The mode for ``DO_SET_MODE`` params 2/3 (``None`` for an unknown one).

        Outside AUTO the sub mode is ignored; AUTO with sub mode 0 is LOITER.
        """
        if main == 4:
            return _BY_NUMBERS.get((4, 3 if sub == 0 else sub))
        return _BY_NUMBERS.get((main, 0))


_BY_NUMBERS = {m.value: m for m in Px4Mode}

#: AUTOPILOT_VERSION capabilities PX4 reports (MISSION_INT is the one MAVSDK needs
#: before it uploads anything).
CAPABILITIES = (
    mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
    | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_FTP
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_TERRAIN
    | mavlink.MAV_PROTOCOL_CAPABILITY_FLIGHT_TERMINATION
    | mavlink.MAV_PROTOCOL_CAPABILITY_COMPASS_CALIBRATION
    | mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
    | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
)

# ---------------------------------------------------------------------------------
# extension fields pymavlink's generated dialect lacks


def _with_extensions(
    base: type, extra_names: list[str], extra_types: list[str], extra_fmt: str
) -> type:
    """A subclass of a generated message class with extension fields appended."""

    names = list(base.fieldnames) + extra_names
    fmt = base.native_format.decode() + extra_fmt
    unpacker = struct.Struct(fmt)
    n_base = len(base.fieldnames)

    def __init__(self, *args, **kwargs):  # type: ignore[no-untyped-def]
        ext = [kwargs.pop(n, 0) for n in extra_names]
        base_args = list(args[:n_base])
        ext[: len(args) - n_base] = list(args[n_base:])
        base.__init__(self, *base_args, **kwargs)
        self._fieldnames = names
        for n, v in zip(extra_names, ext, strict=True):
            setattr(self, n, v)

    def pack(self, mav, force_mavlink1=False):  # type: ignore[no-untyped-def]
        values = [getattr(self, n) for n in base.ordered_fieldnames] + [
            getattr(self, n) for n in extra_names
        ]
        return self._pack(
            mav, self.crc_extra, unpacker.pack(*values), force_mavlink1=force_mavlink1
        )

    return type(
        base.__name__,
        (base,),
        {
            "fieldnames": names,
            "ordered_fieldnames": list(base.ordered_fieldnames) + extra_names,
            "fieldtypes": list(base.fieldtypes) + extra_types,
            "native_format": bytearray(fmt.encode()),
            "orders": list(base.orders) + list(range(n_base, len(names))),
            "lengths": list(base.lengths) + [1] * len(extra_names),
            "array_lengths": list(base.array_lengths) + [0] * len(extra_names),
            "unpacker": unpacker,
            "__init__": __init__,
            "pack": pack,
        },
    )


def _install() -> None:
    specs = {
        mavlink.MAVLINK_MSG_ID_MISSION_CURRENT: (
            mavlink.MAVLink_mission_current_message,
            ["mission_id", "fence_id", "rally_points_id"],
            ["uint32_t"] * 3,
            "III",
        ),
        mavlink.MAVLINK_MSG_ID_MISSION_ACK: (
            mavlink.MAVLink_mission_ack_message,
            ["opaque_id"],
            ["uint32_t"],
            "I",
        ),
        mavlink.MAVLINK_MSG_ID_MISSION_COUNT: (
            mavlink.MAVLink_mission_count_message,
            ["opaque_id"],
            ["uint32_t"],
            "I",
        ),
    }
    for msg_id, (base, names, types, fmt) in specs.items():
        current = mavlink.mavlink_map[msg_id]
        if names[0] in getattr(current, "fieldnames", ()):
            continue  # already installed (or a newer pymavlink that has them)
        mavlink.mavlink_map[msg_id] = _with_extensions(base, names, types, fmt)


_install()
MissionCurrent = mavlink.mavlink_map[mavlink.MAVLINK_MSG_ID_MISSION_CURRENT]
MissionAck = mavlink.mavlink_map[mavlink.MAVLINK_MSG_ID_MISSION_ACK]
MissionCount = mavlink.mavlink_map[mavlink.MAVLINK_MSG_ID_MISSION_COUNT]


def new_codec(system_id: int = 1, component_id: int = 1) -> mavlink.MAVLink:
    """A MAVLink 2 encoder/parser with the extension-aware messages registered."""
    mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
    mav.robust_parsing = True
    return mav
