"""The CiA 402 object dictionary of one drive, and that of the emulated tracker node.

One definition serves both sides: the host's ``canopen.RemoteNode`` and the emulator's
``canopen.LocalNode`` are built from it (built in code instead of an EDS file: the
objects are few and their types are what the host relies on).

Objects (CiA 301 communication, CiA 402 drive profile): 0x1000 device type, 0x1001 error
register, 0x1006 cycle period [µs], 0x1017 producer heartbeat [ms], RPDO 1-2 and TPDO 1-2
communication/mapping (0x1400/0x1600, 0x1800/0x1A00), 0x603F error code, 0x6040
controlword, 0x6041 statusword, 0x605A quick stop option, 0x6060/0x6061 mode of operation
(display), 0x6064 position actual [counts], 0x606C velocity actual [counts/s], 0x6076 rated
torque [mN·m], 0x6077 torque actual [‰ of rated], 0x607A target position [counts], 0x6081
profile velocity [counts/s], 0x60C2 interpolation time period, 0x6502 supported modes.
"""

from __future__ import annotations

from canopen import objectdictionary as odm

DEVICE_TYPE_SERVO = 0x00020192
"""0x1000 of a CiA 402 servo drive (profile 402, servo type)."""
MODE_PP = 1
"""0x6060 value of profile position mode."""
MODE_CSP = 8
"""0x6060 value of cyclic synchronous position mode."""
TRACKER_POSITION_UNIT = 1.0e-7
"""Tip coordinate unit of the emulated tracker's objects [m] (0.1 µm; INTEGER32)."""
TRACKER_QUALITY_UNIT = 1.0e-7
"""RMS error unit of the emulated tracker's quality object [m] (UNSIGNED32)."""
TRACKER_OK, TRACKER_MISSING, TRACKER_OUT_OF_VOLUME = 0, 1, 2
"""Frame status codes of the emulated tracker (object 0x2001)."""


def _var(
    name: str,
    index: int,
    subindex: int,
    data_type: int,
    access: str = "rw",
    default: int | None = 0,
) -> odm.ODVariable:
    var = odm.ODVariable(name, index, subindex)
    var.data_type = data_type
    var.access_type = access
    var.default = default
    return var


def _record(
    od: odm.ObjectDictionary, name: str, index: int, members: list[tuple[str, int, str, int]]
) -> None:
    """A record whose sub 0 holds the highest sub-index; members (name, type, access, default)."""
    rec = odm.ODRecord(name, index)
    rec.add_member(_var("Highest sub-index", index, 0, odm.UNSIGNED8, "ro", len(members)))
    for sub, (mname, dtype, access, default) in enumerate(members, start=1):
        rec.add_member(_var(mname, index, sub, dtype, access, default))
    od.add_object(rec)


def _pdo_objects(
    od: odm.ObjectDictionary, comm: int, mapping: int, cob_id: int, entries: list[int]
) -> None:
    """PDO communication and mapping records with a default mapping (``entries`` are
    index << 16 | sub << 8 | bits); SYNC-driven (transmission type 1)."""
    _record(
        od,
        f"PDO communication 0x{comm:04X}",
        comm,
        [
            ("COB-ID", odm.UNSIGNED32, "rw", cob_id),
            ("Transmission type", odm.UNSIGNED8, "rw", 1),
            ("Inhibit time", odm.UNSIGNED16, "rw", 0),
            ("Reserved", odm.UNSIGNED8, "rw", 0),
            ("Event timer", odm.UNSIGNED16, "rw", 0),
        ],
    )
    rec = odm.ODRecord(f"PDO mapping 0x{mapping:04X}", mapping)
    rec.add_member(_var("Number of mapped objects", mapping, 0, odm.UNSIGNED8, "rw", len(entries)))
    for sub in range(1, 9):
        value = entries[sub - 1] if sub <= len(entries) else 0
        rec.add_member(_var(f"Mapped object {sub}", mapping, sub, odm.UNSIGNED32, "rw", value))
    od.add_object(rec)


def _entry(index: int, bits: int, subindex: int = 0) -> int:
    return index << 16 | subindex << 8 | bits


def _common(od: odm.ObjectDictionary, device_type: int) -> None:
    od.add_object(_var("Device type", 0x1000, 0, odm.UNSIGNED32, "ro", device_type))
    od.add_object(_var("Error register", 0x1001, 0, odm.UNSIGNED8, "ro", 0))
    od.add_object(_var("Communication cycle period", 0x1006, 0, odm.UNSIGNED32, "rw", 0))
    od.add_object(_var("Producer heartbeat time", 0x1017, 0, odm.UNSIGNED16, "rw", 0))


def drive_dictionary(node_id: int) -> odm.ObjectDictionary:
    """The object dictionary of the CiA 402 drive with CANopen id ``node_id``.

    Default PDO mapping (what the host also configures at bring-up): RPDO1 controlword +
    target position, TPDO1 statusword + position actual, TPDO2 velocity actual + torque
    actual, all on SYNC."""
    od = odm.ObjectDictionary()
    od.node_id = node_id
    _common(od, DEVICE_TYPE_SERVO)
    _pdo_objects(od, 0x1400, 0x1600, 0x200 + node_id, [_entry(0x6040, 16), _entry(0x607A, 32)])
    _pdo_objects(od, 0x1401, 0x1601, 0x80000300 + node_id, [])
    _pdo_objects(od, 0x1800, 0x1A00, 0x180 + node_id, [_entry(0x6041, 16), _entry(0x6064, 32)])
    _pdo_objects(od, 0x1801, 0x1A01, 0x280 + node_id, [_entry(0x606C, 32), _entry(0x6077, 16)])
    for name, index, dtype, access in [
        ("Error code", 0x603F, odm.UNSIGNED16, "ro"),
        ("Controlword", 0x6040, odm.UNSIGNED16, "rw"),
        ("Statusword", 0x6041, odm.UNSIGNED16, "ro"),
        ("Quick stop option code", 0x605A, odm.INTEGER16, "rw"),
        ("Modes of operation", 0x6060, odm.INTEGER8, "rw"),
        ("Modes of operation display", 0x6061, odm.INTEGER8, "ro"),
        ("Position actual value", 0x6064, odm.INTEGER32, "ro"),
        ("Velocity actual value", 0x606C, odm.INTEGER32, "ro"),
        ("Motor rated torque", 0x6076, odm.UNSIGNED32, "rw"),
        ("Torque actual value", 0x6077, odm.INTEGER16, "ro"),
        ("Target position", 0x607A, odm.INTEGER32, "rw"),
        ("Profile velocity", 0x6081, odm.UNSIGNED32, "rw"),
        ("Supported drive modes", 0x6502, odm.UNSIGNED32, "ro"),
    ]:
        od.add_object(_var(name, index, 0, dtype, access, 0))
    od[0x605A].default = 2  # quick stop: decelerate on the quick stop ramp, then hold
    od[0x6502].default = (1 << (MODE_PP - 1)) | (1 << (MODE_CSP - 1))
    _record(
        od,
        "Interpolation time period",
        0x60C2,
        [
            ("Interpolation time period value", odm.UNSIGNED8, "rw", 0),
            ("Interpolation time index", odm.INTEGER8, "rw", -3),
        ],
    )
    return od


def tracker_dictionary(node_id: int) -> odm.ObjectDictionary:
    """The object dictionary of the emulated tracker node (manufacturer objects).

    0x2000:1-3 tip position x, y, z [0.1 µm] in the reference sensor's frame, 0x2001
    frame status (0 ok, 1 missing, 2 out of volume), 0x2002 RMS error [0.1 µm], 0x2003
    frame time [µs of emulator time], 0x2004 frame number. TPDO1: x, y; TPDO2: z, status,
    frame number; TPDO3: frame time, RMS error; all on SYNC."""
    od = odm.ObjectDictionary()
    od.node_id = node_id
    _common(od, 0)
    _record(
        od,
        "Tip position",
        0x2000,
        [
            ("x", odm.INTEGER32, "ro", 0),
            ("y", odm.INTEGER32, "ro", 0),
            ("z", odm.INTEGER32, "ro", 0),
        ],
    )
    od.add_object(_var("Frame status", 0x2001, 0, odm.UNSIGNED8, "ro", TRACKER_MISSING))
    od.add_object(_var("RMS error", 0x2002, 0, odm.UNSIGNED32, "ro", 0))
    od.add_object(_var("Frame time", 0x2003, 0, odm.UNSIGNED32, "ro", 0))
    od.add_object(_var("Frame number", 0x2004, 0, odm.UNSIGNED16, "ro", 0))
    _pdo_objects(
        od, 0x1800, 0x1A00, 0x180 + node_id, [_entry(0x2000, 32, 1), _entry(0x2000, 32, 2)]
    )
    _pdo_objects(
        od,
        0x1801,
        0x1A01,
        0x280 + node_id,
        [_entry(0x2000, 32, 3), _entry(0x2001, 8), _entry(0x2004, 16)],
    )
    _pdo_objects(od, 0x1802, 0x1A02, 0x380 + node_id, [_entry(0x2003, 32), _entry(0x2002, 32)])
    return od
