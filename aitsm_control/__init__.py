"""TDE-AITSM control of cable-driven manipulators (Wang et al., IEEE Access 2018)."""

__version__ = '0.1.0'
