"""The vibrotactile belt: the VIB8 board."""
