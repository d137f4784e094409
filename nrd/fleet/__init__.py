"""The fleet: several vehicles flying one formation in one room frame."""
