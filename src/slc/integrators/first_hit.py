"""``slc_path_aov``: ``slc_path`` plus the first-hit albedo and normal that a denoiser reads.

Each camera sample's radiance is exactly ``slc_path``'s (same sampler draws, same light sampler);
the camera ray is intersected once more, without consuming random numbers, and the diffuse
reflectance and shading normal at its first hit are returned as six AOV channels. The film
averages them with the same pixel filter and the passes accumulate them with the radiance, so the
denoiser's guides come from the very samples it denoises (0 where the ray leaves the scene).
"""
from slc.backend import dr, mi
from slc.integrators.slc_path import SlcPathIntegrator

#: AOV channels after RGB, in film order.
AOV_NAMES = ("albedo.R", "albedo.G", "albedo.B", "normal.X", "normal.Y", "normal.Z")


class SlcPathAovIntegrator(SlcPathIntegrator):
    def aov_names(self):
        return list(AOV_NAMES)

    def sample(self, scene, sampler, ray, medium=None, active=True):
        result, valid, _ = super().sample(scene, sampler, ray, medium, active)
        si = scene.ray_intersect(mi.Ray3f(ray), ray_flags=mi.RayFlags.All, coherent=True, active=active)
        hit = si.is_valid()
        albedo = dr.select(hit, si.bsdf().eval_diffuse_reflectance(si, hit), 0.0)
        normal = dr.select(hit, si.sh_frame.n, 0.0)
        return result, valid, [albedo.x, albedo.y, albedo.z, normal.x, normal.y, normal.z]


mi.register_integrator("slc_path_aov", lambda props: SlcPathAovIntegrator(props))
