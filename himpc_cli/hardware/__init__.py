"""backend=hardware: CiA 402 drives over CANopen, the EM-tracker adapter, and the emulator."""
