"""``slc_path``: a unidirectional path tracer whose next-event estimation is a pluggable light sampler.

At every path vertex x with BSDF f and throughput beta, the estimate adds

    beta * sum_j weight_j * w_L * f(x, y_j) L(y_j) G / q(y_j)                (next-event estimation)
    beta * w_B * L(hit)          for BSDF-sampled rays that hit a light     (implicit connection)

with y_j drawn on the chosen light j with density q per solid angle (``LightSet.sample_point``;
BSDF hits read the same q from ``LightSet.pdf_point``), the sampler's weights (``samplers.base``)
and the power heuristic w_L = (m q)^2 / ((m q)^2 + p_f^2), w_B = 1 - w_L, where m = m_i(x) is the
sampler's selection mass (a BSDF hit's from the sampler's draw at x: ``samplers.base``) and p_f the
BSDF density (both per solid angle). Infinite
lights (environment, constant, directional) are estimated separately, each with one sample per
vertex and mass 1: environment and constant emitters through their own ``sample_direction``,
MIS-weighted the same way, and directional lights (deltas: weight 1) as data, all of them in one
loop (``LightSet.sample_directional``). A scene without finite lights has no light sampler (``samplers.make`` gives
None) and only those terms. Paths end at ``max_depth`` vertices (-1: no limit, as in Mitsuba) or
by Russian roulette after ``rr_depth``.

Parameters: ``max_depth`` (5), ``rr_depth`` (5), ``hide_emitters`` (false: as in Mitsuba's
``path``, camera rays that hit a light return 0), ``light_sampler`` ('power'), and the options that
light sampler declares (``samplers.options_of``: for example ``k``, ``tolerance``, ``exposure``);
any other parameter is an error.
"""
from slc.backend import dr, mi
from slc.lights import EMITTER, LightSet
from slc import render, samplers
from slc.samplers.base import LightChoice

#: Ray offsets off a surface: OFFSET_ABS + OFFSET_REL * max|p| along the normal. Mitsuba's own
#: spawn_ray offsets by (1 + max|p|) * 8.9e-5, 0.9 m at 10^4 from the origin (8.9 m at 10^5): a room
#: there loses its contact shadows and leaks light. A float32 hit on a triangle is off its plane by
#: < 1 ulp (measured: 0.77 * 2^-24 * max|p|); rays leaving a tilted quad at 10^4-10^5 at grazing
#: angles hit it again at 2 * 2^-24 (0.05 %), never at 4 (of 800k): 8 is twice that. The absolute
#: floor is Mitsuba's near the origin.
OFFSET_ABS = 8.94e-5
OFFSET_REL = 8 * 2.0 ** -24
#: Mitsuba's math::ShadowEpsilon: a shadow ray ends this fraction of its length short of its target.
SHADOW_EPSILON = 8.94e-4

#: Ours, and those Mitsuba's ``SamplingIntegrator`` reads itself; the rest go to the light sampler.
_OWN = ("max_depth", "rr_depth", "hide_emitters", "light_sampler", "block_size", "samples_per_pass", "timeout")
DEFAULT_MAX_DEPTH = 5


def power_heuristic(a, b):
    """a^2 / (a^2 + b^2) in ratio form, 1 / (1 + (b/a)^2) or (a/b)^2 / (1 + (a/b)^2), so that it
    stays finite where a^2 overflows float32 (m q > 1.8e19: a grazing sample on a tiny triangle)
    and at a or b = inf. h(a, b) + h(b, a) = 1 whenever a or b is positive (both inf: 1/2 each);
    h(0, b) = 0, so two strategies that cannot take a sample both weigh it 0."""
    a_big = a >= b
    r = dr.select(a_big, b / a, a / b)  # in [0, 1], NaN only for 0/0 and inf/inf
    r2 = dr.square(r)
    w = dr.select(a_big, 1.0, r2) / (1.0 + r2)
    return dr.select(a > 0, dr.select(a == b, 0.5, w), 0.0)


def offset(p, n, d):
    """p moved off its surface (unit normal n; 0: no surface) to the side that d points to."""
    mag = OFFSET_ABS + OFFSET_REL * dr.max(dr.abs(p))
    return p + n * dr.mulsign(mag, dr.dot(n, d))


def spawn_ray(si, d):
    """A ray leaving ``si`` along d, offset relative to the point's magnitude (``OFFSET_REL``)."""
    return mi.Ray3f(offset(si.p, si.n, d), d, si.time, si.wavelengths)


def spawn_ray_between(si, y, n_y):
    """A shadow ray from ``si`` to the point y on a light with normal n_y (0 for a point light or
    a far point): both ends are moved off their surfaces, so that a light point that float32 put
    a little behind its own triangle cannot hide behind that triangle."""
    o = offset(si.p, si.n, y - si.p)
    d = offset(y, n_y, si.p - y) - o
    dist = dr.norm(d)
    return mi.Ray3f(o, d / dist, dist * (1.0 - SHADOW_EPSILON), si.time, si.wavelengths)


def visible(scene, si, y, n_y, active):
    """``active`` where nothing blocks the shadow ray from ``si`` to y (``spawn_ray_between``)."""
    return active & ~scene.ray_test(spawn_ray_between(si, y, n_y), active)


class SlcPathIntegrator(mi.SamplingIntegrator):
    def __init__(self, props=mi.Properties()):
        super().__init__(props)
        max_depth = int(props.get("max_depth", DEFAULT_MAX_DEPTH))
        if max_depth < -1:
            raise ValueError(f"max_depth must be -1 (no limit) or >= 0, got {max_depth}")
        self.max_depth = 0xFFFFFFFF if max_depth == -1 else max_depth
        self.rr_depth = int(props.get("rr_depth", 5))
        self.hide_emitters = bool(props.get("hide_emitters", False))
        self.sampler_name = props.get("light_sampler", "power")
        self.sampler_options = {k: props[k] for k in props.keys() if k not in _OWN}
        try:
            samplers.check_options(self.sampler_name, self.sampler_options)
        except ValueError as e:
            raise ValueError(f"slc_path: {e}") from None
        self.lights = self.light_sampler = self._scene = None
        self._pass_ready = self._in_render = False

    # -- set-up -------------------------------------------------------------------------------
    def prepare(self, scene, light_sampler=None, lights=None):
        """Extract the scene's lights and build (or adopt) the light sampler."""
        self.lights = lights or LightSet(scene)
        self.light_sampler = light_sampler or samplers.make(self.sampler_name, self.lights, scene=scene,
                                                            **self.sampler_options)
        self._scene = scene

    def begin_pass(self, seed, pass_index):
        """Per-pass light-sampler state (SLC: new xi, refit) for the next ``mi.render``."""
        if self._scene is None:
            raise RuntimeError("call prepare(scene) before begin_pass")
        if self.light_sampler is not None:
            self.light_sampler.begin_pass(seed, pass_index)
        self._pass_ready = True

    def render(self, scene, sensor=0, seed=0, spp=0, develop=True, evaluate=True):
        """One pass. Without a ``begin_pass`` since the last pass, the per-pass state is drawn
        from the render seed, so a plain ``mi.render(..., seed=i)`` loop averages correctly."""
        if self._in_render:  # Mitsuba re-enters with the Sensor overload: the pass is set up
            return super().render(scene, sensor, seed, spp, develop, evaluate)
        if self._scene is not scene:
            self.prepare(scene)
        first_seed = int(dr.ravel(seed)[0]) if dr.is_array_v(seed) else int(seed)
        if self.light_sampler is not None and self.light_sampler.chooses and self.light_sampler.inner is None:
            render.choose(scene, self, first_seed, max(int(spp), 1), None, render.Accumulation(), False,
                          {"stop": None, "in_pass": False})  # auto's pilot
        if not self._pass_ready and self.light_sampler is not None:
            self.light_sampler.begin_pass(first_seed, 0)
        self._pass_ready, self._in_render = False, True
        try:
            return super().render(scene, sensor, seed, spp, develop, evaluate)
        finally:
            self._in_render = False

    # -- light connections ----------------------------------------------------------------------
    def _unshadowed(self, si, bsdf, choice, u, active):
        """Light ``choice.index``'s point y and its MIS-weighted contribution without visibility."""
        y = self.lights.sample_point(choice.index, si, u, active & choice.active)
        f, pf = bsdf.eval_pdf(mi.BSDFContext(), si, si.to_local(y.d), y.ok)
        w_mis = dr.select(y.delta, 1.0, power_heuristic(choice.mass * y.pdf, pf))
        return y, dr.select(y.ok, f * y.weight * (choice.weight * w_mis), 0.0)

    def _shadowed(self, scene, si, bsdf, choice, u, active):
        """``_unshadowed``'s contribution times the visibility of its point (no shadow ray where it is 0)."""
        y, F = self._unshadowed(si, bsdf, choice, u, active)
        return dr.select(visible(scene, si, y.p, y.n, y.ok & dr.any(F != 0.0)), F, 0.0)

    def _connect(self, scene, si, bsdf, choices, sampler, one_ray, active):
        """Explicit connections to a draw's choices: a shadow ray each, or with ``one_ray`` one
        shadow ray to the choice j picked with probability F_j / sum F (F_j its unshadowed
        contribution's largest channel), weighted sum F / F_j: E = sum_j F_j V_j, the same estimate
        (resampled importance sampling of the sum; no extra variance where all are visible or none).

        One choice is connected in a symbolic ``if`` (a packet none of whose lanes has a light skips
        it); several in one symbolic loop up to each lane's last active choice, so that the
        connection is traced once per draw, not once per choice (slc at k = 4: a pass
        0.87-0.94x the time, docs/slc.md), and a lane whose reservoir kept fewer lights stops sooner."""
        if len(choices) == 1:
            c = choices[0]
            return dr.if_stmt(args=(c.index, c.weight, c.mass, sampler.next_2d(active)), cond=active & c.active,
                              true_fn=lambda index, weight, mass, u: self._shadowed(
                                  scene, si, bsdf, LightChoice(index, weight, mass, mi.Bool(True)), u, active),
                              false_fn=lambda index, weight, mass, u: mi.Spectrum(0.0))
        if not one_ray:
            end = mi.UInt32(0)
            for j, c in enumerate(choices):
                end = dr.select(active & c.active, j + 1, end)

            def pick(s, field):
                """Field ``field`` of choice s."""
                v = getattr(choices[-1], field)
                for j in range(len(choices) - 2, -1, -1):
                    v = dr.select(s == j, getattr(choices[j], field), v)
                return v

            def body(s, total, sampler):
                c = LightChoice(*(pick(s, f) for f in ("index", "weight", "mass", "active")))
                return s + 1, total + self._shadowed(scene, si, bsdf, c, sampler.next_2d(), c.active), sampler

            _, total, _ = dr.while_loop(state=(mi.UInt32(0), mi.Spectrum(0.0), sampler), cond=lambda s, t, smp: s < end,
                                        body=body, labels=("choice", "total", "sampler"), label="slc_connect")
            return total
        parts = [self._unshadowed(si, bsdf, c, sampler.next_2d(active), active) for c in choices]
        lum = [dr.max(F) for _, F in parts]
        total = sum(lum[1:], lum[0])
        u = sampler.next_1d(active) * total
        (y, F), pick, below = parts[0], lum[0], lum[0]
        p, n, ok = y.p, y.n, y.ok
        for (yj, Fj), lj in zip(parts[1:], lum[1:]):  # j such that lum_0 + ... + lum_j-1 <= u < ... + lum_j
            take = (u >= below) & (lj > 0)
            p, n, ok = dr.select(take, yj.p, p), dr.select(take, yj.n, n), dr.select(take, yj.ok, ok)
            F, pick = dr.select(take, Fj, F), dr.select(take, lj, pick)
            below += lj
        return dr.select(visible(scene, si, p, n, ok & (pick > 0)), F * (total / pick), 0.0)

    def _infinite_nee(self, scene, emitter, si, bsdf, sampler, active):
        """One sample of an infinite emitter's own ``sample_direction`` (mass 1)."""
        ds, w = emitter.sample_direction(si, sampler.next_2d(active), active)
        ok = active & (ds.pdf > 0)
        ok = visible(scene, si, ds.p, mi.Normal3f(0.0), ok)
        f, pf = bsdf.eval_pdf(mi.BSDFContext(), si, si.to_local(ds.d), ok)
        w_mis = dr.select(ds.delta, 1.0, power_heuristic(ds.pdf, pf))
        return dr.select(ok, f * w * w_mis, 0.0)

    def _nee(self, scene, sampler, si, bsdf, beta, depth, active):
        """-> (next-event estimate at si, the light sampler's ``drawn`` for the BSDF side's mass);
        ``beta``, the path's throughput at si, and ``depth``, its vertex index, go to the light
        sampler (slc scales its ranges by one and shares a xi set among neighbouring lanes per the other)."""
        result, drawn = mi.Spectrum(0.0), ()
        if self.light_sampler is not None:
            result, drawn = self.light_sampler.estimate(
                si.p, si.sh_frame.n, sampler, active,
                lambda choices, smp, one_ray: self._connect(scene, si, bsdf, choices, smp, one_ray, active), beta,
                depth)
        for i in self.lights.infinite_emitters:
            result += self._infinite_nee(scene, scene.emitters()[i], si, bsdf, sampler, active)
        if self.lights.num_directional:
            result += self._directional_nee(scene, si, bsdf, active)
        return result, drawn

    def _directional_nee(self, scene, si, bsdf, active):
        """One shadow ray to each directional light, in one symbolic loop over their arrays."""
        lights = self.lights

        def body(k, acc):
            y = lights.sample_directional(k, si, active)
            ok = visible(scene, si, y.p, y.n, active)
            f = bsdf.eval(mi.BSDFContext(), si, si.to_local(y.d), ok)
            return k + 1, acc + dr.select(ok, f * y.weight, 0.0)

        n = dr.width(active)
        _, acc = dr.while_loop((dr.zeros(mi.UInt32, n), dr.zeros(mi.Spectrum, n)),
                               lambda k, acc: k < lights.num_directional, body, label="directional")
        return acc

    def _hit_light(self, scene, si, ray, prev_si, prev_n, prev_drawn, prev_pdf, prev_delta, first, active):
        """Radiance of an emitter hit by the ray, MIS-weighted against explicit connections."""
        lights = self.lights
        em = si.emitter(scene, active)
        hit = active & (em != None)  # noqa: E711 - Dr.Jit pointer comparison
        Le = em.eval(si, hit)
        surface = hit & si.is_valid()
        q = mi.Float(0.0)  # density of the light strategy (sample_point) for this hit
        m = mi.Float(0.0)  # and the light sampler's mass
        if lights.num_lights:
            j = lights.hit_index(si, em, surface)
            # Triangle lights use the stored radiance on the side their shading normal faces, as
            # Mitsuba's area emitter and sample_point do.
            tri = surface & (dr.gather(mi.UInt32, lights.kind, j, surface) != EMITTER)
            radiance = lights.triangle(j, tri, vertices=False)[-1]
            Le = dr.select(tri, dr.select(dr.dot(si.sh_frame.n, ray.d) < 0, radiance, 0.0), Le)
            q = lights.pdf_point(j, prev_si, si, surface)
            if self.light_sampler is not None:
                m = dr.select(surface, self.light_sampler.mass(prev_si.p, prev_n, j, surface, prev_drawn), 0.0)
        if scene.environment() is not None:  # the one infinite emitter a ray can hit
            miss = hit & ~si.is_valid()
            ds = mi.DirectionSample3f(scene, si, prev_si)
            q = dr.select(miss, scene.environment().pdf_direction(prev_si, ds, miss), q)
            m = dr.select(miss, 1.0, m)
        w = dr.select(first | prev_delta, 1.0, power_heuristic(prev_pdf, m * q))
        return dr.select(hit, Le * w, 0.0)

    # -- the path -------------------------------------------------------------------------------
    @dr.syntax
    def sample(self, scene, sampler, ray, medium=None, active=True):
        ctx = mi.BSDFContext()
        # --------------------- Configure loop state ----------------------
        ray = mi.Ray3f(ray)                          # Current ray (a copy: the caller's is not changed)
        active = mi.Bool(active) & (self.max_depth > 0)  # Active SIMD lanes
        result = mi.Spectrum(0.0)                    # Radiance accumulator
        beta = mi.Spectrum(1.0)                      # Path throughput weight
        depth = mi.UInt32(0)                         # Depth of the current vertex
        # What the previous vertex leaves for the MIS weight of an emitter the ray hits
        prev_si = dr.zeros(mi.Interaction3f)         # The previous vertex x (camera: unused)
        prev_n = mi.Normal3f(0.0, 0.0, 1.0)          # Its shading normal, for the light sampler's mass
        prev_drawn = self.light_sampler.undrawn() if self.light_sampler is not None else ()  # and its draw there
        prev_pdf = mi.Float(1.0)                     # BSDF density of the ray's direction at x
        prev_delta = mi.Bool(True)                   # A delta BSDF lobe (or the camera): no MIS
        while dr.hint(active, max_iterations=self.max_depth, label="slc_path"):
            si = scene.ray_intersect(ray, ray_flags=mi.RayFlags.All, coherent=(depth == 0), active=active)

            # ---------------------- Direct emission ----------------------
            seen = active & ~((depth == 0) & self.hide_emitters)
            result += beta * self._hit_light(scene, si, ray, prev_si, prev_n, prev_drawn, prev_pdf, prev_delta,
                                             depth == 0, seen)

            # ---------------------- Emitter sampling ----------------------
            active_next = active & si.is_valid() & (depth + 1 < self.max_depth)
            bsdf = si.bsdf(ray)
            smooth = active_next & mi.has_flag(bsdf.flags(), mi.BSDFFlags.Smooth)
            nee, drawn = self._nee(scene, sampler, si, bsdf, beta, depth, smooth)
            result += beta * nee

            # ------------------------ BSDF sampling ------------------------
            bs, bw = bsdf.sample(ctx, si, sampler.next_1d(), sampler.next_2d(), active_next)

            # ---- Update loop variables based on current interaction -----
            beta *= bw
            prev_si, prev_n, prev_drawn = mi.Interaction3f(si), si.sh_frame.n, drawn
            prev_pdf = bs.pdf
            prev_delta = mi.has_flag(bs.sampled_type, mi.BSDFFlags.Delta)
            ray = spawn_ray(si, si.to_world(bs.wo))
            depth += 1

            # -------------------- Stopping criterion ---------------------
            # Russian roulette: survive with q = min(max(beta) * eta^2, 0.95) after rr_depth.
            rr_q = dr.minimum(dr.max(beta) * dr.square(bs.eta), 0.95)
            use_rr = depth >= self.rr_depth
            survive = ~use_rr | (sampler.next_1d() < rr_q)
            beta = dr.select(use_rr, beta / rr_q, beta)
            active = active_next & survive & (bs.pdf > 0) & (dr.max(beta) > 0)
        return result, depth != 0, []


mi.register_integrator("slc_path", lambda props: SlcPathIntegrator(props))
