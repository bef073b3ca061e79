"""Teachers: one protocol, simulated teachers with noise models, and a person at a keyboard."""

from soaprl.teachers.base import (
    PRESETS,
    ReferenceTeacher,
    Teacher,
    TeacherNoise,
    preset,
)

__all__ = ["PRESETS", "ReferenceTeacher", "Teacher", "TeacherNoise", "preset"]
