"""The bending-machine plant: the HairpinBender FMU (C sources in ``sources/``, the
``modelDescription.xml`` template beside them), its cached fmpy build (:mod:`plant_fmu.build`),
the Python driver :class:`plant_fmu.driver.Bender`, and the virtual cell (:mod:`plant_fmu.cell`)."""
