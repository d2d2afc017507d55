"""The plant-emulator process: the emulated drives of every protocol and the integrated arm
(whose models live in :mod:`hil_common.models`, shared with the controller side)."""
