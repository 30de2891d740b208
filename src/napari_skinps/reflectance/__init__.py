"""Reflectance models (thesis Ch. 3) behind one registry.

Modules
-------
::

    core    Reflectance models used by the renderer (and, later, by model-based photometric stereo).
    models  Phong, Blinn–Phong, Oren–Nayar and Ward reflectance models (thesis §3.1.2, §3.1.3, §3.1.5).
"""

from .core import (REFLECTANCE_MODELS, SKIN_REFRACTIVE_INDEX, VIEW_DIR, LambertParams, ReflectanceModel,
                   TorranceSparrowParams, beckmann_distribution, fresnel_dielectric, fresnel_normal_incidence,
                   fresnel_schlick, geometric_attenuation, lambert, reflectance_model, torrance_sparrow,
                   torrance_sparrow_brdf)
from .models import (BlinnPhongParams, OrenNayarParams, PhongParams, WardAnisotropicParams, WardParams, blinn_phong,
                     blinn_phong_brdf, oren_nayar, oren_nayar_brdf, phong, phong_brdf, tangent_frame, ward,
                     ward_anisotropic, ward_anisotropic_brdf, ward_brdf)

__all__ = ["REFLECTANCE_MODELS", "SKIN_REFRACTIVE_INDEX", "VIEW_DIR", "BlinnPhongParams", "LambertParams",
           "OrenNayarParams", "PhongParams", "ReflectanceModel", "TorranceSparrowParams", "WardAnisotropicParams",
           "WardParams", "beckmann_distribution", "blinn_phong", "blinn_phong_brdf", "fresnel_dielectric",
           "fresnel_normal_incidence", "fresnel_schlick", "geometric_attenuation", "lambert", "oren_nayar",
           "oren_nayar_brdf", "phong", "phong_brdf", "reflectance_model", "tangent_frame", "torrance_sparrow",
           "torrance_sparrow_brdf", "ward", "ward_anisotropic", "ward_anisotropic_brdf", "ward_brdf"]
