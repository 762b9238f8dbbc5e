"""cyclonedds' pure-Python IDL layer (``IdlStruct``, the field types ``types``), imported without
the rest of cyclonedds.

The message mirrors (:mod:`.messages`, :mod:`.services`) are ``cyclonedds.idl`` classes: their
fields, CDR codec and type names are defined there once, for both backends. But ``import
cyclonedds.idl`` first runs the ``cyclonedds`` package's own ``__init__``, which imports every
binding of the C library (core, qos, domain, topic, pub, sub, builtin, dynamic) and loads libddsc:
~0.15 s of CPU on this machine, which a node on the rclpy backend paid at every start without
using any of it.
``cyclonedds.idl`` itself imports nothing outside its own folder (cyclonedds 11); should a later
version need more, the plain import is the fallback.

So, when cyclonedds is not loaded yet, its package module is created from its spec *without running
its ``__init__``*, only for as long as ``cyclonedds.idl`` takes to import, and then removed from
``sys.modules`` again: the first ``import cyclonedds...`` of the dds backend then loads the real
package as usual, whose ``from . import idl`` finds this same ``cyclonedds.idl`` module (one
``IdlStruct`` class for the mirrors and the DDS topics). Tested in test/test_transport_messages.py.
"""

import importlib
import importlib.util
import sys


def _import_idl():
    """(``cyclonedds.idl``, ``cyclonedds.idl.types``)"""
    if 'cyclonedds' not in sys.modules:                 # else the package is loaded (or loading): use it
        spec = importlib.util.find_spec('cyclonedds')   # (finds it, does not execute it)
        if spec is not None and spec.submodule_search_locations is not None:
            sys.modules['cyclonedds'] = importlib.util.module_from_spec(spec)   # its __init__ not run
            try:
                return importlib.import_module('cyclonedds.idl'), importlib.import_module('cyclonedds.idl.types')
            except ImportError:
                # a cyclonedds whose idl layer needs the package's __init__: forget what this try
                # loaded and import it the usual way below (slower start, same classes)
                for name in [m for m in sys.modules if m.startswith('cyclonedds.')]:
                    del sys.modules[name]
            finally:
                del sys.modules['cyclonedds']
    # loaded already, or not installed (then the usual ImportError)
    return importlib.import_module('cyclonedds.idl'), importlib.import_module('cyclonedds.idl.types')


_idl, types = _import_idl()
IdlStruct = _idl.IdlStruct

__all__ = ['IdlStruct', 'types']
