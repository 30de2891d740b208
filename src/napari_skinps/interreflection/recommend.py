"""Which height a researcher should look at and measure first, and why (Qt-free).

recommended_channel   channel names → (channel, reason): the single channel the evidence says is least biased

Interreflection and subsurface scattering both make every channel's wrinkles too shallow, and both grow with the
channel's albedo and diffusion length, which are largest in red and smallest in blue for skin (Anderson & Parrish,
"The optics of human skin", J. Invest. Dermatol. 77, 1981; Jacques, "Optical properties of biological tissues: a
review", Phys. Med. Biol. 58, 2013). On independent path-traced renders (issue 13) the wrinkle depth ratio was
blue > green > red under both effects, so the shortest wavelength is recommended. A corrected height from
``skinps correct`` is preferred over any single channel where the correction's report says it beats them.
The one exception on the bench: a glossy surface (a white specular lobe) makes every channel too deep, blue
most, and red is then the best channel; names alone cannot tell, the channels' PS albedos can
(:mod:`napari_skinps.interreflection.auto`, which corrects that case instead of picking a channel).
"""

from __future__ import annotations

#: Channels from least to most biased by interreflection and subsurface scattering (see the module docstring).
PREFERENCE = ("blue", "green", "white", "red")


def recommended_channel(channels) -> tuple[str, str]:
    """The channel to show and measure by default.

    Parameters
    ----------
    channels : iterable of str
        Channel names of a reconstruction (e.g. ``("red", "green", "blue")``).

    Returns
    -------
    channel : str
        The least biased channel present; the first channel when none of :data:`PREFERENCE` is present.
    reason : str
        One sentence saying why, for a summary or a report.
    """
    names = tuple(channels)
    if not names:
        from .errors import InterreflectionError
        raise InterreflectionError("the reconstruction has no channels to recommend from")
    for name in PREFERENCE:
        if name in names:
            if name == names[0] and len(names) == 1:
                return name, f"{name} is the only channel"
            return name, (f"{name}: the shortest wavelength present scatters least under the skin and "
                          "interreflects least, so its wrinkles are the least flattened")
    return names[0], f"{names[0]}: no channel of known wavelength; the first one is shown"
