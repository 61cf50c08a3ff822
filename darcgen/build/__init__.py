"""Rendered code made runnable: the compiler, ctypes and NumPy controllers, driver, cross build."""
