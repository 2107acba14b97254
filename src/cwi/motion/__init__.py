"""Human motion import (BVH today; AMASS, presets and HumanMotion next) and, later, retargeting."""
