"""Local NED <-> latitude/longitude, as PX4's map projection (azimuthal equidistant) converts them,
and the distance of a point to a line, for the PX4 test port."""

import math
from typing import Tuple

Vec3 = Tuple[float, float, float]

EARTH_RADIUS_M = 6371000.0


class CoordinateTransformation:
    """Projection around a reference point (home): north/east in metres <-> degrees."""

    def __init__(self, ref_latitude_deg: float, ref_longitude_deg: float) -> None:
        self._lat0 = math.radians(ref_latitude_deg)
        self._lon0 = math.radians(ref_longitude_deg)

    def local_from_global(self, latitude_deg: float, longitude_deg: float) -> Tuple[float, float]:
        lat = math.radians(latitude_deg)
        dlon = math.radians(longitude_deg) - self._lon0
        cos_c = math.sin(self._lat0) * math.sin(lat) + math.cos(self._lat0) * math.cos(lat) * math.cos(dlon)
        cos_c = max(-1.0, min(1.0, cos_c))
        c = math.acos(cos_c)
        k = c / math.sin(c) if abs(c) > 1e-12 else 1.0
        north = k * (math.cos(self._lat0) * math.sin(lat) - math.sin(self._lat0) * math.cos(lat) * math.cos(dlon))
        east = k * math.cos(lat) * math.sin(dlon)
        return north * EARTH_RADIUS_M, east * EARTH_RADIUS_M

    def global_from_local(self, north_m: float, east_m: float) -> Tuple[float, float]:
        x = north_m / EARTH_RADIUS_M
        y = east_m / EARTH_RADIUS_M
        c = math.hypot(x, y)
        if c < 1e-12:
            return math.degrees(self._lat0), math.degrees(self._lon0)
        sin_c, cos_c = math.sin(c), math.cos(c)
        lat = math.asin(cos_c * math.sin(self._lat0) + x * sin_c * math.cos(self._lat0) / c)
        lon = self._lon0 + math.atan2(
            y * sin_c, c * math.cos(self._lat0) * cos_c - x * math.sin(self._lat0) * sin_c
        )
        return math.degrees(lat), math.degrees(lon)


def point_to_line_distance(point: Vec3, start: Vec3, end: Vec3) -> float:
    """Distance of point to the infinite line through start and end (to start if they coincide)."""
    d = [e - s for s, e in zip(start, end)]
    p = [q - s for s, q in zip(start, point)]
    length2 = sum(v * v for v in d)
    if length2 < 1e-12:
        return math.sqrt(sum(v * v for v in p))
    t = sum(a * b for a, b in zip(p, d)) / length2
    closest = [s + t * v for s, v in zip(start, d)]
    return math.dist(point, closest)
