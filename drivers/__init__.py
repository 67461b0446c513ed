"""Device drivers: one interface per device kind, real implementations on the wire protocols."""
