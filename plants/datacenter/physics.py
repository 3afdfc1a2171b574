"""Physics of the two-zone data center, written once for floats and casadi symbols.

The functions take plain floats or casadi symbols; ``ops`` supplies min, max and if-then-else
for the type at hand, so the embedded simulator (:mod:`.embedded`) and its symbolic model cannot
drift apart. The second half is the exact one-step integration of a zone's affine 2×2 system
that the simulator uses.
"""
from __future__ import annotations

import math

import casadi as ca
import numpy as np

from .params import DataCenterParams, ZoneParams

__all__ = ["cpu_loading_schedule", "supply_fan_power", "minimum_outdoor_air_supply",
           "supply_air_temperature", "ite_power", "zone_heat_rates", "zone_derivatives",
           "hvac_power"]


class _FloatOps:
    # Conditional expressions: three times faster than the min/max builtins on two floats.
    fmin = staticmethod(lambda a, b: a if a < b else b)
    fmax = staticmethod(lambda a, b: a if a > b else b)

    @staticmethod
    def if_else(cond, a, b):
        return a if cond else b


class _SymbolicOps:
    fmin = staticmethod(ca.fmin)
    fmax = staticmethod(ca.fmax)
    if_else = staticmethod(ca.if_else)


def cpu_loading_schedule(hour_of_day):
    """The example's "Data Center CPU Loading Schedule": 0.5, 0.75, 1.0, 0.8 by time of day.

    Parameters
    ----------
    hour_of_day : array_like
        Hours since midnight, in [0, 24).

    Returns
    -------
    numpy.ndarray
        CPU loading fraction (-).
    """
    h = np.asarray(hour_of_day, dtype=float) % 24.0
    return np.select([h < 6.0, h < 8.0, h < 18.0], [0.5, 0.75, 1.0], 0.8)


def supply_fan_power(p: DataCenterParams, flow):
    """Supply-fan electric power with the cubic fan law, W, for mass flow ``flow`` (kg/s)."""
    design = p.fan_pressure_rise * p.fan_design_flow / (p.air_density * p.fan_efficiency)
    return design * (flow / p.fan_design_flow) ** 3


def minimum_outdoor_air_supply(p: DataCenterParams, flow, t_zone, t_out):
    """Supply temperature with the economizer at minimum outdoor air and no cooling, °C.

    It is the warmest supply the loop can deliver: return air (at zone temperature) mixed with
    the minimum outdoor air, plus the supply fan's heat.
    """
    x = p.min_outdoor_air_fraction
    return x * t_out + (1.0 - x) * t_zone + supply_fan_power(p, flow) / (flow * p.air_cp)


def supply_air_temperature(p: DataCenterParams, setpoint, flow, t_zone, t_out, ops=_FloatOps):
    """Temperature of the air delivered to a zone, °C.

    Every component follows the common set point, so the supply reaches it unless even
    minimum-outdoor-air mixing is colder (there is no heating coil): then it is that mix.
    """
    return ops.fmin(setpoint, minimum_outdoor_air_supply(p, flow, t_zone, t_out))


def ite_power(p: DataCenterParams, zone: ZoneParams, loading, t_inlet):
    """Electric power of one zone's IT equipment including UPS losses, W.

    Parameters
    ----------
    loading : float
        CPU loading fraction (-).
    t_inlet : float
        IT inlet air temperature, °C.
    """
    c = p.cpu_curve
    f = p.ite_fan_curve
    design = zone.ite_design_power
    cpu = p.cpu_fraction * design * (c[0] + c[1] * loading + c[2] * t_inlet)
    fans = (1.0 - p.cpu_fraction) * design * (f[0] + f[1] * loading + f[2] * t_inlet)
    return (cpu + fans) / p.ups_efficiency


def zone_heat_rates(p: DataCenterParams, zone: ZoneParams, t_air, t_mass, t_supply, flow,
                    t_out, loading):
    """Heat rates into a zone's air, W: ``(supply_air, ite, lights, envelope, to_mass)``.

    ``to_mass`` flows from the air into the internal mass. All are affine in the temperatures.
    """
    r = p.recirculation_fraction
    t_inlet = (1.0 - r) * t_supply + r * t_air
    return (flow * p.air_cp * (t_supply - t_air),
            ite_power(p, zone, loading, t_inlet),
            zone.lights_power,
            zone.envelope_ua * (t_out - t_air),
            zone.mass_conductance * (t_air - t_mass))


def zone_derivatives(p: DataCenterParams, zone: ZoneParams, t_air, t_mass, t_supply, flow,
                     t_out, loading):
    """Time derivatives of a zone's air and internal-mass temperatures, K/s.

    Parameters
    ----------
    t_air, t_mass : float
        Zone air and internal-mass temperatures, °C.
    t_supply : float
        Supply-air temperature (see :func:`supply_air_temperature`), °C.
    flow : float
        Supply-air mass flow, kg/s.
    t_out : float
        Outdoor dry bulb, °C.
    loading : float
        CPU loading fraction (-).

    Returns
    -------
    tuple
        ``(dT_air/dt, dT_mass/dt, heat_flows)`` with ``heat_flows`` mapping each heat source
        into the zone (supply air, IT equipment, lights, envelope) to its rate in W.
    """
    supply, ite, lights, envelope, to_mass = zone_heat_rates(p, zone, t_air, t_mass, t_supply,
                                                             flow, t_out, loading)
    d_air = (supply + ite + lights + envelope - to_mass) / p.air_capacity(zone)
    d_mass = to_mass / zone.mass_capacity
    flows = {"supply_air": supply, "ite": ite, "lights": lights, "envelope": envelope}
    return d_air, d_mass, flows


def _cop(p: DataCenterParams, zone: ZoneParams, t_out, ops):
    factor = 1.0 + p.cop_temperature_slope * (p.cop_rating_temperature - t_out)
    return zone.cooling_cop * ops.fmin(1.6, ops.fmax(0.5, factor))


def hvac_power(p: DataCenterParams, zone: ZoneParams, setpoint, flow, t_zone, t_out, t_dew,
               ops=_FloatOps):
    """Electric power of one zone's air loop, W: supply fan, evaporative coolers and coil.

    The economizer mixes outdoor and return air towards the set point less the fan heat; the
    direct and then the indirect evaporative cooler (secondary air: outdoor) take the air
    towards the wet bulb; the coil removes what is left above the set point.
    """
    fan = supply_fan_power(p, flow)
    fan_heat = fan / (flow * p.air_cp)
    x = p.min_outdoor_air_fraction
    mix_min = x * t_out + (1.0 - x) * t_zone
    target = setpoint - fan_heat
    t_mix = ops.if_else(t_out < t_zone, ops.fmin(mix_min, ops.fmax(target, t_out)), mix_min)
    t_fan = t_mix + fan_heat
    k = p.wet_bulb_depression_ratio
    wet_bulb_mixed = t_fan - k * ops.fmax(0.0, t_fan - t_dew)       # same moisture as outdoors
    wet_bulb_out = t_out - k * ops.fmax(0.0, t_out - t_dew)
    t_dec = ops.fmin(t_fan, ops.fmax(setpoint, t_fan - p.dec_effectiveness
                                     * (t_fan - wet_bulb_mixed)))
    t_iec = ops.fmin(t_dec, ops.fmax(setpoint, t_dec - p.iec_effectiveness
                                     * ops.fmax(0.0, t_dec - wet_bulb_out)))
    evaporative = p.evaporative_power_ratio * flow * p.air_cp * (t_fan - t_iec)
    coil_load = flow * p.air_cp * ops.fmax(0.0, t_iec - setpoint)
    coil = coil_load / _cop(p, zone, t_out, ops) * (1.0 + zone.cooling_aux_fraction)
    return fan + evaporative + coil


# -------------------------------------------------------------- exact step of one zone


def _supply_reaches_setpoint(p, setpoint, flow, t_air, t_out) -> bool:
    """True when the loop can deliver its set point (the usual branch of the supply model)."""
    return setpoint <= minimum_outdoor_air_supply(p, flow, t_air, t_out)


def _zone_rhs(p, zone, t_air, t_mass, setpoint, flow, t_out, loading, reached):
    """``(dT_air/dt, dT_mass/dt)`` in K/s with the supply branch fixed to ``reached``."""
    t_supply = setpoint if reached else minimum_outdoor_air_supply(p, flow, t_air, t_out)
    s, i, l, e, m = zone_heat_rates(p, zone, t_air, t_mass, t_supply, flow, t_out, loading)
    return (s + i + l + e - m) / p.air_capacity(zone), m / zone.mass_capacity


def _affine_zone(p, zone, setpoint, flow, t_out, loading, reached):
    """Matrix ``A`` (1/s) and vector ``b`` (K/s) of the zone ODE ``dx/dt = A x + b``.

    Within a supply branch the supply temperature is affine in the zone temperature, so the
    derivatives are affine in ``(T_air, T_mass)`` and three evaluations give ``A`` and ``b``.
    ``A`` depends on the flow and the branch only (set point, outdoor temperature and loading
    enter additively: the ITE curves have no loading × temperature term).
    Returns ``((a00, a01, a10, a11), (b0, b1))``.
    """
    b0, b1 = _zone_rhs(p, zone, 0.0, 0.0, setpoint, flow, t_out, loading, reached)
    r0, r1 = _zone_rhs(p, zone, 1.0, 0.0, setpoint, flow, t_out, loading, reached)
    m0, m1 = _zone_rhs(p, zone, 0.0, 1.0, setpoint, flow, t_out, loading, reached)
    return (r0 - b0, m0 - b0, r1 - b1, m1 - b1), (b0, b1)


def _step_operator(A, dt):
    """Coefficients that advance ``dx/dt = A x + b`` by ``dt`` seconds exactly (2×2).

    Returns ``(Ainv, E, M)``, each a 4-tuple of a 2×2 matrix: ``Ainv = A⁻¹``, ``E = exp(A dt)``
    for the end state and ``M = (exp(A dt) - I)(A dt)⁻¹`` for the interval average. Both use
    Sylvester's formula ``g(A) = (g(l1)(A - l2 I) - g(l2)(A - l1 I)) / (l1 - l2)``; the
    eigenvalues are real and distinct because the zone is an RC network (``a01·a10 > 0``).
    """
    a, b, c, d = A
    half_tr = 0.5 * (a + d)
    root = math.sqrt(0.25 * (a - d) ** 2 + b * c)
    l1, l2 = half_tr + root, half_tr - root
    det = a * d - b * c
    g1, g2 = math.exp(l1 * dt), math.exp(l2 * dt)
    h1 = (g1 - 1.0) / (l1 * dt) if l1 != 0.0 else 1.0
    h2 = (g2 - 1.0) / (l2 * dt) if l2 != 0.0 else 1.0
    inv = 1.0 / (l1 - l2)

    def sylvester(k1, k2):
        return ((k1 * (a - l2) - k2 * (a - l1)) * inv, (k1 - k2) * b * inv,
                (k1 - k2) * c * inv, (k1 * (d - l2) - k2 * (d - l1)) * inv)

    return (d / det, -b / det, -c / det, a / det), sylvester(g1, g2), sylvester(h1, h2)


def _apply_step(operator, b, x0):
    """End state and interval-average state from :func:`_step_operator` output."""
    (i00, i01, i10, i11), (e00, e01, e10, e11), (m00, m01, m10, m11) = operator
    xs0 = -(i00 * b[0] + i01 * b[1])          # steady state x_ss = -A⁻¹ b
    xs1 = -(i10 * b[0] + i11 * b[1])
    d0, d1 = x0[0] - xs0, x0[1] - xs1
    return ((xs0 + e00 * d0 + e01 * d1, xs1 + e10 * d0 + e11 * d1),
            (xs0 + m00 * d0 + m01 * d1, xs1 + m10 * d0 + m11 * d1))


def _equilibrium(p, zone, setpoint, flow, t_out, loading, reached=True):
    """Steady ``(T_air, T_mass)`` of a zone for constant inputs, °C."""
    A, b = _affine_zone(p, zone, setpoint, flow, t_out, loading, reached)
    a, bb, c, d = A
    det = a * d - bb * c
    return -(d * b[0] - bb * b[1]) / det, -(-c * b[0] + a * b[1]) / det


# ------------------------------------------------------------------------------- plant
