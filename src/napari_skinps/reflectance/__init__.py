"""Reflectance models (thesis Ch. 3) behind one registry; import every name from here.

Modules
-------
::

    registry          ReflectanceModel, REFLECTANCE_MODELS, reflectance_model, ReflectanceError; shared conventions.
    lambert           Lambert (thesis eq. 3.10).
    torrance_sparrow  Torrance–Sparrow with Beckmann D, Fresnel F and masking G (thesis eqs. 3.19–3.25).
    phong             Phong and Blinn–Phong (thesis eqs. 3.11–3.14).
    oren_nayar        Oren–Nayar rough diffuse (thesis eqs. 3.15–3.18).
    ward              Ward isotropic and anisotropic (thesis eqs. 3.26–3.27), tangent_frame.

Registered models
-----------------
======================  ================  ==========  ==================================================
name                    kind              reciprocal  parameters
======================  ================  ==========  ==================================================
lambert                 diffuse           yes         LambertParams
torrance_sparrow        specular          yes         TorranceSparrowParams
phong, blinn_phong      diffuse+specular  no          PhongParams, BlinnPhongParams
oren_nayar              diffuse           yes         OrenNayarParams
ward, ward_anisotropic  diffuse+specular  yes         WardParams, WardAnisotropicParams
======================  ================  ==========  ==================================================

A new model is a module that defines its image-term function and a frozen parameter dataclass and calls
``registry._register(ReflectanceModel(...))``; import it below so the package registers it.
"""

from .registry import (REFLECTANCE_MODELS, VIEW_DIR, ReflectanceError, ReflectanceModel, ReflectanceTypeError,
                       reflectance_model)
# importing the model modules registers them (registry imports none of them: no cycle)
from .lambert import LambertParams, lambert
from .torrance_sparrow import (SKIN_REFRACTIVE_INDEX, TorranceSparrowParams, beckmann_distribution,
                               fresnel_dielectric, fresnel_normal_incidence, fresnel_schlick, geometric_attenuation,
                               torrance_sparrow, torrance_sparrow_brdf)
from .phong import BlinnPhongParams, PhongParams, blinn_phong, blinn_phong_brdf, phong, phong_brdf
from .oren_nayar import OrenNayarParams, oren_nayar, oren_nayar_brdf
from .ward import (WardAnisotropicParams, WardParams, tangent_frame, ward, ward_anisotropic, ward_anisotropic_brdf,
                   ward_brdf)

__all__ = ["REFLECTANCE_MODELS", "SKIN_REFRACTIVE_INDEX", "VIEW_DIR", "BlinnPhongParams", "LambertParams",
           "OrenNayarParams", "PhongParams", "ReflectanceError", "ReflectanceModel", "ReflectanceTypeError",
           "TorranceSparrowParams", "WardAnisotropicParams", "WardParams", "beckmann_distribution", "blinn_phong",
           "blinn_phong_brdf", "fresnel_dielectric", "fresnel_normal_incidence", "fresnel_schlick",
           "geometric_attenuation", "lambert", "oren_nayar", "oren_nayar_brdf", "phong", "phong_brdf",
           "reflectance_model", "tangent_frame", "torrance_sparrow", "torrance_sparrow_brdf", "ward",
           "ward_anisotropic", "ward_anisotropic_brdf", "ward_brdf"]
