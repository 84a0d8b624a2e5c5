"""Where components run: FMUs and Python components, in this process or their own.

- :mod:`.fmu_component`, :mod:`.python_component` - an FMU, a ``module:Class`` as a
  component (the Python one resolved from allowed places only);
- :mod:`.python_host`, :mod:`.python_host_child`, :mod:`.child` - a Python component in
  a process of its own, and the child-process transport both process hosts use;
- :mod:`.fmi` - hosting FMUs by concern (archive, description, FMI 2/3 backends, the
  process host and its shared-memory channel, the C batch stepper, named FMUs);
- :mod:`.cores`, :mod:`.blas` - the CPUs this process may use, one BLAS thread;
- :mod:`.toolchain`, :mod:`.userfiles` - the C compiler and this user's cache.
"""
