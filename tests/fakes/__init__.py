"""Fakes of the hardware drivers the device adapters use (``liveteach.devices.hands``), each
behaving as its library's sources and documentation say; the tests put them in ``sys.modules``."""
