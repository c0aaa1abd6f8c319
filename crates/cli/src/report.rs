//! Everything `kiln` prints: summaries on stdout (none with --quiet), errors on
//! stderr.

use crate::cmd::{lightmap, normal, preview, unwrap};
use kiln_bake::lightmap::check::Report;
use kiln_bake::lightmap::directional::Directional;
use kiln_bake::lightmap::quality::LayoutQuality;

pub fn error(message: &str) {
    eprintln!("kiln: error: {message}");
}

fn layout(q: &LayoutQuality) {
    println!(
        "  layout: {} charts, {:.1} % used, L2 stretch mean {:.3} max {:.3}, density spread {:.2}, padding {} texels, overlaps {}",
        q.charts, q.utilization_percent, q.stretch_mean, q.stretch_max, q.density_spread, q.padding_texels, q.overlaps
    );
}

fn warnings(w: &[String]) {
    for w in w {
        println!("  warning: {w}");
    }
}

pub fn unwrap(o: &unwrap::Outcome) {
    match o {
        unwrap::Outcome::Layout { args, .. } | unwrap::Outcome::Projected { args, .. } if args.quiet => {}
        unwrap::Outcome::Layout {
            args,
            plan,
            files,
            seconds,
        } => {
            println!(
                "unwrapped {} → {} in {seconds:.2}s",
                args.scene.display(),
                args.out.display()
            );
            layout(&plan.quality);
            for f in &files[2..] {
                println!("  atlas picture: {}", f.display());
            }
            warnings(&plan.warnings);
        }
        unwrap::Outcome::Projected {
            args,
            stats: s,
            seconds,
            files,
        } => {
            println!(
                "projected {} → {} in {seconds:.2}s",
                args.scene.display(),
                args.out.display()
            );
            println!(
                "  {} nodes ({} mesh copies), {} primitives, {} triangles; vertices {} → {}",
                s.nodes, s.clones, s.primitives, s.triangles, s.vertices_in, s.vertices_out
            );
            if s.seam_triangles + s.pole_corners > 0 {
                println!(
                    "  seam: {} triangles moved across u = 0/1, {} corners on the axis or a pole",
                    s.seam_triangles, s.pole_corners
                );
            }
            if s.tangent_primitives > 0 {
                println!("  MikkTSpace TANGENTs on {} primitives", s.tangent_primitives);
            }
            for f in files {
                println!("  wrote {}", f.display());
            }
            warnings(&s.warnings);
        }
    }
}

pub fn lightmap(o: &lightmap::Outcome) {
    let b = match o {
        lightmap::Outcome::UpToDate { quiet: true, .. } => return,
        lightmap::Outcome::UpToDate { out, .. } => {
            println!(
                "up to date: {} (scene, inputs and settings unchanged; --force rebakes)",
                out.display()
            );
            return;
        }
        lightmap::Outcome::Baked(b) if b.quiet => return,
        lightmap::Outcome::Baked(b) => b,
        lightmap::Outcome::Part(p) if p.quiet => return,
        lightmap::Outcome::Part(p) => {
            println!(
                "baked shard {} of {} → {} (shard from {})",
                p.shard,
                p.scene.display(),
                p.out.display(),
                p.source
            );
            println!(
                "  {} texels traced in {:.2}s on {} threads, total {:.2}s; join every shard's part with `kiln merge`",
                p.texels, p.trace_s, p.threads, p.total_s
            );
            return;
        }
    };
    let (s, t, bake) = (&b.bake.stats, &b.bake.timings, &b.bake);
    match b.merged {
        0 => println!("baked {} → {}", b.scene.display(), b.written.dir.display()),
        n => println!(
            "merged {n} parts of {} → {}",
            b.scene.display(),
            b.written.dir.display()
        ),
    }
    println!(
        "  {} atlases of {r}×{r}, {} texels, {} triangles ({} degenerate skipped)",
        bake.atlases.len(),
        s.texels,
        s.triangles,
        s.degenerate_triangles,
        r = b.settings.resolution
    );
    match b.merged {
        0 => println!(
            "  {} rays, {:.2} Mrays/s on {} threads",
            s.rays, s.mrays_per_s, b.threads
        ),
        n => println!(
            "  {} rays, traced by the {n} shards (and the merge's adaptive rounds)",
            s.rays
        ),
    }
    let pilot = if t.pilot > 0.0 {
        format!("emitter pilot {:.2}s, ", t.pilot)
    } else {
        String::new()
    };
    println!(
        "  time: import {:.2}s, {pilot}unwrap {:.2}s, geometry {:.2}s, bvh {:.2}s, layout {:.2}s, raster {:.2}s, trace {:.2}s, denoise {:.2}s, dilate {:.2}s, seams {:.2}s, total {:.2}s",
        b.import_s, t.unwrap, t.geometry, t.bvh, t.layout, t.raster, t.trace, t.denoise, t.dilate, t.seams, b.total_s
    );
    if let Some(((p, _), rays)) = &bake.probes {
        println!(
            "  probes: {} on a {:?} grid at spacing {}, {} inside geometry, {} rays in {:.2}s ({:.2} ms per probe)",
            p.probes.len(),
            p.grid.counts,
            p.grid.spacing,
            p.invalid,
            rays,
            t.probes,
            t.probes * 1e3 / p.probes.len().max(1) as f64
        );
    }
    if let Some(r) = &bake.reflections {
        let sizes: Vec<String> = r
            .file
            .probes
            .iter()
            .map(|p| format!("{}² × {} levels", p.size, p.levels))
            .collect();
        println!(
            "  reflection probes: {} ({}), {} rays: captured in {:.2}s, prefiltered in {:.2}s",
            r.file.probes.len(),
            sizes.join(", "),
            r.rays,
            r.capture_s,
            r.prefilter_s
        );
    }
    layout(&bake.layout);
    skipped(bake, &b.settings);
    warnings(&b.written.warnings);
}

/// The end-of-bake list of what was skipped and why.
fn skipped(bake: &kiln_bake::LightmapBake, settings: &kiln_bake::LightmapSettings) {
    let k = &bake.skipped;
    let s = &bake.stats;
    for n in &k.receivers {
        println!(
            "  skipped: node {} '{}' gets no light map ({})",
            n.node, n.name, n.reason
        );
    }
    for n in &k.non_casters {
        println!(
            "  skipped: node {} '{}' casts no shadows ({})",
            n.node, n.name, n.reason
        );
    }
    for l in &k.lights {
        println!("  skipped: light '{}' ({})", l.name, l.reason);
    }
    let c = &k.light_samples_culled;
    if c.total() > 0 {
        println!(
            "  skipped: {} shadow rays to lights that cannot reach the point ({} out of range, {} outside the cone, {} behind the surface)",
            c.total(),
            c.range,
            c.cone,
            c.behind
        );
    }
    if let Some(e) = settings.target_error {
        let full = s.texels * settings.samples as u64;
        println!(
            "  adaptive: {} of {} texels converged to {e} before {} samples; {} of {} path samples saved ({:.1} %), {:.1} per texel",
            k.converged_texels,
            s.texels,
            settings.samples,
            k.samples_saved,
            full,
            100.0 * k.samples_saved as f64 / full.max(1) as f64,
            s.samples_traced as f64 / s.texels.max(1) as f64
        );
    }
    if let Some(sp) = &s.sparse {
        println!(
            "  sparse indirect: traced at {} sites, {} checks and {} refined texels ({} paths each, spacing {}; {} of {} checks disagreed), interpolated at {} texels",
            sp.sites,
            sp.checks,
            sp.refined,
            sp.site_samples,
            sp.spacing,
            sp.disagreeing_checks,
            sp.checks,
            sp.interpolated
        );
    }
    if let Some(sm) = &s.seams {
        println!(
            "  seams: {} edges stitched ({} points, {} texels); mismatch across them {:.2} % → {:.2} % (relative RMS); valid texels moved {:.3} % RMS (in the error estimate)",
            sm.edges,
            sm.points,
            sm.texels,
            100.0 * sm.mismatch_before,
            100.0 * sm.mismatch_after,
            100.0 * sm.change
        );
    }
    if !bake.directional.is_none() {
        let why = if settings.directional == Directional::Auto {
            " (auto: light-mapped materials have normal maps)"
        } else {
            ""
        };
        println!(
            "  directional: {}{why}, L1 in lightmap-<i>-dir.exr",
            bake.directional.name()
        );
    }
    match bake.stats.noise_calibration.filter(|c| c.factor < 1.0) {
        Some(c) => println!(
            "  estimated error: relative RMSE {:.4} (noise² × {:.2}, calibrated against the differences between neighbouring texels)",
            bake.estimated_rel_rmse, c.factor
        ),
        None => println!("  estimated error: relative RMSE {:.4}", bake.estimated_rel_rmse),
    }
}

pub fn normal(r: &normal::Ran) {
    if r.quiet {
        return;
    }
    let (verb, outcome) = match &r.outcome {
        normal::Done::Part {
            shard,
            source,
            texels,
            trace_s,
        } => {
            println!(
                "baked shard {shard} → {} (shard from {source}): {texels} texels in {trace_s:.2}s; join every shard's part with `kiln merge`",
                r.out.display()
            );
            return;
        }
        normal::Done::Job(o) => ("baked".to_string(), o),
        normal::Done::Merged(n, o) => (format!("merged {n} parts →"), o),
    };
    match outcome {
        kiln_bake::normal::Outcome::UpToDate => println!(
            "up to date: {} (inputs and settings unchanged; --force rebakes)",
            r.out.display()
        ),
        kiln_bake::normal::Outcome::Baked {
            summary, warnings: w, ..
        } => {
            warnings(w);
            println!("{verb} {} ({summary}) in {:.2}s", r.out.display(), r.seconds);
        }
    }
}

pub fn check(report: &Report, json: bool) {
    if json {
        println!("{}", serde_json::to_string_pretty(report).expect("report serialises"));
        return;
    }
    println!("checking {} against {}", report.dir.display(), report.scene.display());
    for c in &report.checks {
        println!("  {:<10} {}  {}", c.name, if c.ok { "ok  " } else { "FAIL" }, c.summary);
        for f in &c.failures {
            println!("      {}: {}", f.file.display(), f.message);
        }
    }
    println!("{}", if report.ok { "bake ok" } else { "bake check failed" });
}

pub fn preview(r: &preview::Rendered) {
    if r.args.quiet {
        return;
    }
    println!(
        "rendered {} → {} ({}×{}) on {} in {:.2}s",
        r.args.gltf.display(),
        r.args.out.display(),
        r.args.width,
        r.args.height,
        r.adapter,
        r.seconds
    );
    if !r.drawn.is_empty() {
        let shadows = if r.args.no_shadows {
            "without shadow maps"
        } else {
            "with shadow maps"
        };
        println!("realtime lights: {} ({shadows})", r.drawn.join(", "));
    }
    for u in &r.undrawn {
        println!("warning: light {u}");
    }
}
