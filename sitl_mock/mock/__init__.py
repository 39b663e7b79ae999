"""A mock MAVLink autopilot fleet (PX4 and ArduPilot Copter flavours) for CI and laptops.

The protocol logic is pure and clock-driven (:mod:`.mission_server`, :mod:`.vehicle`); sockets
live in :mod:`.transport` and :mod:`.fleet` only, so unit tests run it on a fake clock over an
in-memory link.
"""
