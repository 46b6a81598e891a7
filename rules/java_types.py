"""The Java types of Jerboa embeddings that gmrules holds, by their simple name.

Jerboa declares each embedding with a Java class (``some.package.Vec3``,
``java.lang.Double``); gmrules reads a JBA file's values and declares a JME file's
embeddings only when the class's simple name (the package is ignored) is one of these.
"""

from __future__ import annotations

__all__ = ["JAVA_TYPES", "POINT_NAMES", "WRITE_TYPES", "gmrules_type"]

JAVA_TYPES: dict[str, str] = {
    **dict.fromkeys(("Vec3", "Vector3", "Point3", "Normal3", "Vec3D", "Point3D",
                     "Vector3D", "Point", "Vector"), "vec3"),
    **dict.fromkeys(("Double", "Float", "double", "float"), "float"),
    **dict.fromkeys(("Integer", "Long", "Short", "int", "long"), "int"),
    **dict.fromkeys(("Boolean", "boolean"), "bool"),
    **dict.fromkeys(("Mat3", "Matrix3"), "mat3"),
}
"""Simple name of a Java class -> gmrules type."""

POINT_NAMES = ("pos", "point", "position", "points")
"""Names of Jerboa's point embedding: the first 3D vector of one of these names on the
vertex orbit is gmrules' ``pos``."""

WRITE_TYPES: dict[str, str] = {"vec3": "gmrules.Vec3", "float": "java.lang.Double",
                               "int": "java.lang.Integer", "bool": "java.lang.Boolean",
                               "mat3": "gmrules.Mat3"}
"""gmrules type -> the Java class name gmrules writes into a JBA file."""


def gmrules_type(java: str) -> str | None:
    """The gmrules type of a Java class name (``a.b.Vec3`` -> ``vec3``), or None."""
    return JAVA_TYPES.get(java.strip().rsplit(".", 1)[-1])
