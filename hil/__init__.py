"""Soft hardware-in-the-loop over CAN: emulated CiA 408-style axis drives and the DRSC controller as CANopen nodes.

    hil.codec        pure frame encode/decode, scaling, bus-load arithmetic (no bus)
    hil.drive        DriveNode: one axis of the numba plant behind a CANopen node
    hil.sdo_server   the drive's CiA 301 SDO server (expedited, segmented; pure protocol)
    hil.identity     --identity / --eds: the identity and defaults of the device to emulate
    hil.controller   ControllerNode: SYNC producer, TPDO collection, drsc_rt step, RPDOs
    hil.commissioning ControllerNode.configure: the drives set up over SDO and NMT, the read-back of what it wrote
    hil.safe_stop    ControllerNode's safe stop: HOLD, confirmed by TPDO or SDO, retries, NMT pre-operational
    hil.run          run_hil (one process), run_controller / serve / serve_drives (separate processes),
                     simulate_reference (the simulation a lockstep run equals), hil_summary
    hil.bus          --bus specs, fault injection on send, capture logs
    hil.netns        loopback_multicast: a private network namespace, multicast on lo (bench --processes)
    hil.rt           absolute-deadline waits, SCHED_FIFO + mlockall
    hil.cli          the `drsc hil ...` subcommands
    drsc_drive.dbc   frame layout (cantools, SavvyCAN)
    drsc_drive.eds   the drive's object dictionary (canopen, CANopen tools)

Submodules are imported lazily (``import hil`` stays cheap).
"""
