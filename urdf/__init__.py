"""URDF/xacro sources shipped with prru_pin as package data (located by prru_pin.model.locate_urdf)."""
