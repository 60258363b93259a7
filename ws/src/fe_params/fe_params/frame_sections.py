"""Material and cross-section of the 3D frame model's beams (:mod:`fe_params.frame`).

The paper's arm is a solid CAD model (Solidworks -> ANSYS, Sec. 3.1); its link cross-sections
are not published. The frame model replaces each link by a straight prismatic beam of the
paper's aluminium (Table 2) whose cross-section is *derived from the link's mass*
(Table 1): a circular tube of outer radius ``r_o`` and inner radius ``r_i = c r_o``
(``c`` = wall ratio, ``c = 0`` a solid bar) with

    rho A L = m,   A = pi r_o^2 (1 - c^2)   =>   r_o = sqrt(m / (rho pi L (1 - c^2))),

so the beams carry exactly the links' mass (0.604 kg in total). This is an assumption of
the model, not the paper's geometry; the section's second moments (and hence the link
stiffness and rotary inertia) follow from it and differ from Table 4.
"""

from collections.abc import Mapping
from dataclasses import dataclass
import math
from typing import Any


class FrameError(ValueError):
    """Invalid input to the frame model; the message names the argument, expected vs. found."""


def _check(name: str, value: Any, rule: str) -> float:
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise FrameError(f'{name}: expected a number, found {value!r}') from None
    ok = (
        math.isfinite(number)
        and {'positive': number > 0, 'nonnegative': number >= 0, 'any': True}[rule]
    )
    if not ok:
        need = {
            'positive': 'a finite value > 0',
            'nonnegative': 'a finite value >= 0',
            'any': 'a finite value',
        }[rule]
        raise FrameError(f'{name}: expected {need}, found {value!r}')
    return number


MATERIAL_KEYS = {
    'density_kg_m3': 'fe.material.density_kg_m3',
    'youngs_modulus_pa': 'fe.material.youngs_modulus_pa',
    'poisson_ratio': 'fe.material.poisson_ratio',
}


@dataclass(frozen=True)
class IsotropicMaterial:
    """Homogeneous isotropic linear-elastic material (paper Table 2: aluminium alloy).

    Parameters
    ----------
    density_kg_m3 : float
        Mass density ``rho`` [kg/m^3], > 0 (Table 2: 2770).
    youngs_modulus_pa : float
        Young's modulus ``E`` [Pa], > 0 (Table 2: 7.16e10).
    poisson_ratio : float
        Poisson's ratio ``nu``, in (-1, 0.5) (Table 2: 0.33).

    Raises
    ------
    FrameError
        A value is non-finite, ``rho <= 0``, ``E <= 0`` or ``nu`` outside (-1, 0.5).
    """

    density_kg_m3: float
    youngs_modulus_pa: float
    poisson_ratio: float

    def __post_init__(self):
        for name, rule in (
            ('density_kg_m3', 'positive'),
            ('youngs_modulus_pa', 'positive'),
            ('poisson_ratio', 'any'),
        ):
            object.__setattr__(self, name, _check(name, getattr(self, name), rule))
        if not -1.0 < self.poisson_ratio < 0.5:
            raise FrameError(
                f'poisson_ratio: expected a value in (-1, 0.5), found {self.poisson_ratio!r}'
            )

    @property
    def shear_modulus_pa(self) -> float:
        """Shear modulus ``G = E / (2 (1 + nu))`` [Pa]."""
        return self.youngs_modulus_pa / (2.0 * (1.0 + self.poisson_ratio))

    @classmethod
    def from_params(
        cls, params: Mapping[str, Any], origin: str = '<params>'
    ) -> 'IsotropicMaterial':
        """The material of a flat params dictionary (keys ``fe.material.*``).

        Raises
        ------
        FrameError
            A key is missing or its value is invalid; the message names ``origin`` and key.
        """
        values = {}
        for field_name, key in MATERIAL_KEYS.items():
            if key not in params:
                raise FrameError(f'{origin}: key {key!r}: missing')
            try:
                values[field_name] = _check(
                    field_name, params[key], 'positive' if field_name != 'poisson_ratio' else 'any'
                )
            except FrameError as exc:
                detail = str(exc).split(': ', 1)[1]
                raise FrameError(f'{origin}: key {key!r}: {detail}') from None
        try:
            return cls(**values)
        except FrameError as exc:
            detail = str(exc).split(': ', 1)[1]
            raise FrameError(
                f'{origin}: key {MATERIAL_KEYS["poisson_ratio"]!r}: {detail}'
            ) from None


def cowper_shear_factor(radius_ratio: float, poisson_ratio: float) -> float:
    """Shear correction factor of a circular tube (Cowper 1966).

    .. math::

        \\kappa = \\frac{6 (1+\\nu)(1+c^2)^2}{(7+6\\nu)(1+c^2)^2 + (20+12\\nu) c^2},
        \\qquad c = r_i / r_o,

    which gives ``6(1+nu)/(7+6nu)`` for a solid bar (``c = 0``, 0.886 at ``nu = 0.33``)
    and ``2(1+nu)/(4+3nu)`` for a thin-walled tube (``c -> 1``).
    """
    c2 = radius_ratio**2
    nu = poisson_ratio
    return 6 * (1 + nu) * (1 + c2) ** 2 / ((7 + 6 * nu) * (1 + c2) ** 2 + (20 + 12 * nu) * c2)


@dataclass(frozen=True)
class BeamSection:
    """Cross-section properties of a prismatic beam (local ``x`` = beam axis).

    Parameters
    ----------
    area_m2 : float
        Area ``A`` [m^2], > 0.
    second_moment_y_m4, second_moment_z_m4 : float
        Second moments of area ``I_y``, ``I_z`` about the local ``y``, ``z`` axes [m^4], > 0
        (``I_z`` resists bending in the local ``x-y`` plane).
    torsion_constant_m4 : float
        Saint-Venant torsion constant ``J`` [m^4], > 0 (``J = I_y + I_z`` for a circle).
    shear_factor : float
        Timoshenko shear correction factor ``kappa`` in (0, 1], same in both planes;
        the shear area is ``kappa A``.
    polar_moment_m4 : float, optional
        Polar moment ``I_p`` [m^4] of the section's rotary (torsional) inertia
        ``rho I_p`` per length; default ``I_y + I_z``.

    Raises
    ------
    FrameError
        A value is non-finite or non-positive, or ``kappa > 1``.
    """

    area_m2: float
    second_moment_y_m4: float
    second_moment_z_m4: float
    torsion_constant_m4: float
    shear_factor: float
    polar_moment_m4: float | None = None

    def __post_init__(self):
        for name in (
            'area_m2',
            'second_moment_y_m4',
            'second_moment_z_m4',
            'torsion_constant_m4',
            'shear_factor',
        ):
            object.__setattr__(self, name, _check(name, getattr(self, name), 'positive'))
        if self.shear_factor > 1.0:
            raise FrameError(
                f'shear_factor: expected a value in (0, 1], found {self.shear_factor!r}'
            )
        polar = (
            self.second_moment_y_m4 + self.second_moment_z_m4
            if self.polar_moment_m4 is None
            else self.polar_moment_m4
        )
        object.__setattr__(self, 'polar_moment_m4', _check('polar_moment_m4', polar, 'positive'))

    @classmethod
    def circular_tube(
        cls, outer_radius_m: float, inner_radius_m: float = 0.0, poisson_ratio: float = 0.33
    ) -> 'BeamSection':
        """A solid (``inner_radius_m = 0``) or hollow circular section.

        ``A = pi (r_o^2 - r_i^2)``, ``I_y = I_z = pi (r_o^4 - r_i^4) / 4``,
        ``J = I_p = pi (r_o^4 - r_i^4) / 2``, ``kappa`` from :func:`cowper_shear_factor`.

        Raises
        ------
        FrameError
            ``r_o <= 0``, ``r_i < 0`` or ``r_i >= r_o``.
        """
        r_o = _check('outer_radius_m', outer_radius_m, 'positive')
        r_i = _check('inner_radius_m', inner_radius_m, 'nonnegative')
        if r_i >= r_o:
            raise FrameError(
                f'inner_radius_m: expected a value < outer_radius_m = {r_o!r}, found {r_i!r}'
            )
        second = math.pi * (r_o**4 - r_i**4) / 4.0
        return cls(
            area_m2=math.pi * (r_o**2 - r_i**2),
            second_moment_y_m4=second,
            second_moment_z_m4=second,
            torsion_constant_m4=2.0 * second,
            shear_factor=cowper_shear_factor(r_i / r_o, poisson_ratio),
            polar_moment_m4=2.0 * second,
        )

    @classmethod
    def for_mass(
        cls, mass_kg: float, length_m: float, material: IsotropicMaterial, wall_ratio: float = 0.0
    ) -> 'BeamSection':
        """The circular tube that gives a beam of this length the given mass.

        .. math:: r_o = \\sqrt{\\frac{m}{\\rho \\pi L (1 - c^2)}}, \\qquad r_i = c\\, r_o

        (the module's mass-equivalence assumption; ``c = wall_ratio``, 0 = solid bar).

        Raises
        ------
        FrameError
            ``mass_kg <= 0``, ``length_m <= 0`` or ``wall_ratio`` outside [0, 1).
        """
        mass = _check('mass_kg', mass_kg, 'positive')
        length = _check('length_m', length_m, 'positive')
        c = _check('wall_ratio', wall_ratio, 'nonnegative')
        if c >= 1.0:
            raise FrameError(f'wall_ratio: expected a value in [0, 1), found {wall_ratio!r}')
        r_o = math.sqrt(mass / (material.density_kg_m3 * math.pi * length * (1.0 - c * c)))
        return cls.circular_tube(r_o, c * r_o, material.poisson_ratio)

    @property
    def outer_radius_m(self) -> float:
        """Outer radius of the equivalent solid circle of this area and ``I`` (reporting)."""
        i_mean = 0.5 * (self.second_moment_y_m4 + self.second_moment_z_m4)
        # r_o^2 + r_i^2 = 4 I / A and r_o^2 - r_i^2 = A / pi for a circular tube.
        return math.sqrt(0.5 * (4.0 * i_mean / self.area_m2 + self.area_m2 / math.pi))
