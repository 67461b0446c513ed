"""Small runnable tools that ship with the station (a Zenoh router for one PC)."""
