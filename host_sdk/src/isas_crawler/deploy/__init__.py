"""Putting the crawler's software onto the robot: the Yún's Linux side (provision) and the ATmega (flash)."""
