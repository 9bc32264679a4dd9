"""The steer kinds, one module each (see core/steering/registry.py for the contract). Importing
this package imports every module in it, and each registers its kind: adding a kind is adding a
module here."""

import importlib
import pkgutil

for _m in sorted(pkgutil.iter_modules(__path__), key=lambda m: m.name):
    importlib.import_module(f"{__name__}.{_m.name}")
