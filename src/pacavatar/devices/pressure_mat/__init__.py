"""The operator's pressure mattress: the FSR16 board."""
