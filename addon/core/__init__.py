"""Numpy-only core: optics, beams, CPU irradiance. Imports no ``bpy``.

Units throughout: metres, watts, W/m² for irradiance. Positions are in the
water's local frame (see ``frame.WaterFrame``) so float32 stays exact on the GPU.
"""
