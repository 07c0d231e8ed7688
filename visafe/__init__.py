"""The onboard ViSafe stack: detection, fusion, control. Imports no other project package."""
