//! The see-through plate as the tip camera renders it: against the CPU reference renderer, the
//! analytic projection of the layout, and the sensing pipeline's pose.

use fingereye_render::{
    Instance, Light, Mesh, PlateArt, PrintStyle, Renderer, RendererDesc, ViewPose, ViewSpec,
};
use fingereye_sense::{CameraModel, PlateSensor, SensorConfig};
use fingereye_tags::render::{project_corners, render_plate, Background, RenderOptions};
use fingereye_tags::{BoardLayout, TagFamily};
use image::GrayImage;
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

const BACKGROUND: f32 = 0.35;

fn tip_renderer(camera: &CameraModel) -> Renderer {
    tip_renderer_sampled(camera, 4)
}

/// The tip view with `supersample` sub-rays per pixel axis (1: the print is drawn in the world pass).
fn tip_renderer_sampled(camera: &CameraModel, supersample: u32) -> Renderer {
    let layout = BoardLayout::fingereye_default();
    let family = TagFamily::tag25h9();
    let art = PlateArt::new(&layout, &family, &PrintStyle::default(), 10e-6).expect("plate art");
    let mut view = ViewSpec::new("tip", camera.clone());
    view.plate = Some(0);
    view.supersample = supersample;
    Renderer::new(RendererDesc {
        meshes: vec![Mesh::cuboid([0.01, 0.01, 0.01])],
        textures: Vec::new(),
        plates: vec![art],
        views: vec![view],
        background: [BACKGROUND; 3],
    })
    .expect("renderer (lavapipe: scripts/setup.sh installs mesa-vulkan-drivers)")
}

fn pose(rx: f64, ry: f64, rz: f64, t: [f64; 3]) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(t[0], t[1], t[2]),
        UnitQuaternion::from_scaled_axis(Vector3::new(rx, ry, rz)),
    )
}

fn render_gray(r: &mut Renderer, camera_from_plate: Isometry3<f64>) -> GrayImage {
    let mut p = ViewPose::new(Isometry3::identity());
    p.camera_from_plate = Some(camera_from_plate);
    r.render(&[], &[Light::default()], &[p]).expect("render");
    let rgb = r.view(0).expect("view");
    GrayImage::from_fn(rgb.width(), rgb.height(), |x, y| {
        image::Luma([rgb.get_pixel(x, y).0[1]])
    })
}

#[test]
fn tip_view_matches_the_cpu_reference_renderer() {
    let camera = CameraModel::simulated_tip();
    let mut r = tip_renderer(&camera);
    let layout = BoardLayout::fingereye_default();
    let family = TagFamily::tag25h9();
    let p = pose(0.04, -0.03, 0.2, [0.3e-3, -0.2e-3, 10.5e-3]);
    let gpu = render_gray(&mut r, p);
    let opts = RenderOptions {
        background: Background::Uniform(f64::from(BACKGROUND)),
        blur_sigma_px: 0.0,
        read_noise_dn: 0.0,
        shot_noise: 0.0,
        ..RenderOptions::default()
    };
    let cpu = render_plate(&camera, &p, &layout, &family, &opts).expect("cpu render");
    let n = f64::from(cpu.width() * cpu.height());
    let (mut sum, mut big) = (0.0, 0usize);
    for (a, b) in gpu.as_raw().iter().zip(cpu.as_raw()) {
        let d = (f64::from(*a) - f64::from(*b)).abs();
        sum += d;
        big += usize::from(d > 24.0);
    }
    let mean = sum / n;
    println!("GPU vs CPU tip render: mean |Δ| {mean:.3} DN, {big} pixels over 24 DN");
    assert!(mean < 0.8, "mean |Δ| {mean} DN");
    // Only edge pixels may differ much (4×4 sub-rays on both sides, placed differently).
    assert!(
        (big as f64) < 0.002 * n,
        "{big} pixels differ by more than 24 DN"
    );
}

#[test]
fn rendered_corners_and_pose_agree_with_the_analytic_projection() {
    let camera = CameraModel::simulated_tip();
    let mut r = tip_renderer(&camera);
    let layout = BoardLayout::fingereye_default();
    let family = TagFamily::tag25h9();
    let mut sensor = PlateSensor::new(
        camera.clone(),
        layout.clone(),
        family,
        SensorConfig::default(),
    )
    .expect("sensor");
    let mut corner_errors = Vec::new();
    let mut t_errors = Vec::new();
    let mut r_errors = Vec::new();
    for k in 0..8 {
        let s = k as f64 / 7.0;
        // A pressing sequence with some shear and tilt, as under a real contact.
        let p = pose(
            0.03 * s,
            -0.02 * s,
            0.01 * s,
            [0.2e-3 * s, -0.15e-3 * s, 10.5e-3 - 0.4e-3 * s],
        );
        let img = render_gray(&mut r, p);
        let rep = sensor.process(&img).expect("process");
        assert!(rep.valid, "frame {k}: {:?}", rep.invalid_reason);
        let truth = project_corners(&camera, &p, &layout);
        for t in &rep.tags {
            let (_, c, _) = truth
                .iter()
                .find(|(id, _, _)| *id == t.id)
                .expect("tag in layout");
            for i in 0..4 {
                corner_errors.push((t.corners[i] - c[i]).norm());
            }
        }
        let est = rep.pose.as_ref().expect("pose").camera_from_plate;
        t_errors.push((est.translation.vector - p.translation.vector).norm());
        r_errors.push((est.rotation.inverse() * p.rotation).angle());
    }
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let (mc, mt, mr) = (
        median(&mut corner_errors),
        median(&mut t_errors),
        median(&mut r_errors),
    );
    println!(
        "corners: median {mc:.4} px over {} corners; pose: median {:.3} µm, {:.4} mrad",
        corner_errors.len(),
        mt * 1e6,
        mr * 1e3
    );
    assert!(mc < 0.1, "median corner error {mc} px");
    assert!(mt < 5e-6 && mr < 0.2e-3, "pose error {mt} m, {mr} rad");
}

#[test]
fn the_one_sample_print_of_the_world_pass_matches_the_sub_ray_print() {
    // With one sample per pixel the print is a mip-mapped quad in the world pass, warped through the
    // lens with the world (the policy images' path): it must look like the 4 × 4 sub-ray print and
    // keep its corners within a few tenths of a pixel (resampled twice, so softer edges than the
    // sub-ray path, which keeps the 0.1 px bound the sensing images need).
    let camera = CameraModel::simulated_tip();
    let mut quad = tip_renderer_sampled(&camera, 1);
    let mut rays = tip_renderer_sampled(&camera, 4);
    let layout = BoardLayout::fingereye_default();
    let family = TagFamily::tag25h9();
    let mut sensor = PlateSensor::new(
        camera.clone(),
        layout.clone(),
        family,
        SensorConfig::default(),
    )
    .expect("sensor");
    let p = pose(0.03, -0.02, 0.01, [0.2e-3, -0.15e-3, 10.3e-3]);
    let a = render_gray(&mut quad, p);
    let b = render_gray(&mut rays, p);
    let n = f64::from(a.width() * a.height());
    let mean = a
        .as_raw()
        .iter()
        .zip(b.as_raw())
        .map(|(x, y)| (f64::from(*x) - f64::from(*y)).abs())
        .sum::<f64>()
        / n;
    let rep = sensor.process(&a).expect("process");
    assert!(rep.valid, "{:?}", rep.invalid_reason);
    let truth = project_corners(&camera, &p, &layout);
    let mut errors = Vec::new();
    for t in &rep.tags {
        let (_, c, _) = truth
            .iter()
            .find(|(id, _, _)| *id == t.id)
            .expect("tag in layout");
        for i in 0..4 {
            errors.push((t.corners[i] - c[i]).norm());
        }
    }
    errors.sort_by(f64::total_cmp);
    let mc = errors[errors.len() / 2];
    println!(
        "world-pass print vs sub-rays: mean |Δ| {mean:.3} DN; corners median {mc:.4} px over {}",
        errors.len()
    );
    assert!(mean < 2.0, "mean |Δ| {mean} DN");
    assert!(mc < 0.3, "median corner error {mc} px");
}

#[test]
fn a_box_in_front_of_a_pinhole_lands_where_it_projects() {
    // 64×48 pinhole camera looking down +z at a 2 cm cube 0.5 m away: its silhouette must cover
    // exactly the pixels whose centres project inside it.
    let camera = CameraModel {
        width: 64,
        height: 48,
        fx: 60.0,
        fy: 60.0,
        cx: 31.5,
        cy: 23.5,
        distortion: [0.0; 5],
    };
    let mut r = Renderer::new(RendererDesc {
        meshes: vec![Mesh::cuboid([0.05, 0.05, 0.05])],
        textures: Vec::new(),
        plates: Vec::new(),
        views: vec![ViewSpec::new("pinhole", camera.clone())],
        background: [0.0; 3],
    })
    .expect("renderer");
    let cube = Isometry3::translation(0.013, -0.007, 0.5);
    let inst = Instance::new(0, cube, [1.0, 1.0, 1.0, 1.0]);
    let light = Light {
        direction: [0.0, 0.0, 1.0],
        color: [1.0; 3],
        ambient: 1.0,
    };
    r.render(&[inst], &[light], &[ViewPose::new(Isometry3::identity())])
        .expect("render");
    let img = r.view(0).expect("view");
    let mut wrong = 0;
    for v in 0..48u32 {
        for u in 0..64u32 {
            // The front face is at z = 0.45: the pixel centre's ray hits it inside |x|, |y| < 0.05.
            let x = (f64::from(u) - 31.5) / 60.0 * 0.45 - 0.013;
            let y = (f64::from(v) - 23.5) / 60.0 * 0.45 + 0.007;
            let inside = x.abs() < 0.05 && y.abs() < 0.05;
            let margin = (0.05 - x.abs()).abs().min((0.05 - y.abs()).abs());
            if margin < 0.004 {
                continue; // within half a pixel of the edge
            }
            let lit = img.get_pixel(u, v).0[0] > 128;
            wrong += usize::from(lit != inside);
        }
    }
    assert_eq!(
        wrong, 0,
        "{wrong} pixels on the wrong side of the cube's silhouette"
    );
}

#[test]
fn a_textured_plane_shows_its_texture_the_right_way_round() {
    // A 64 × 64 checker of 32-texel squares, red where (tx/32 + ty/32) is even, blue elsewhere.
    let tex = image::RgbaImage::from_fn(64, 64, |x, y| {
        if (x / 32 + y / 32) % 2 == 0 {
            image::Rgba([255, 0, 0, 255])
        } else {
            image::Rgba([0, 0, 255, 255])
        }
    });
    let camera = CameraModel {
        width: 64,
        height: 64,
        fx: 80.0,
        fy: 80.0,
        cx: 31.5,
        cy: 31.5,
        distortion: [0.0; 5],
    };
    let mut r = Renderer::new(RendererDesc {
        meshes: vec![Mesh::plane(0.1, 0.1)],
        textures: vec![tex],
        plates: Vec::new(),
        views: vec![ViewSpec::new("pinhole", camera)],
        background: [0.0; 3],
    })
    .expect("renderer");
    // The plane faces the camera (rotated half a turn about x), so local +y is image-up.
    let pose = Isometry3::from_parts(
        Translation3::new(0.0, 0.0, 0.5),
        UnitQuaternion::from_scaled_axis(Vector3::new(std::f64::consts::PI, 0.0, 0.0)),
    );
    let mut inst = Instance::new(0, pose, [1.0; 4]);
    inst.texture = Some(0);
    // uv = position × 2.5: local x, y in ±0.1 m cover uv ±0.25, i.e. one square per quadrant.
    inst.uv_scale = 2.5;
    let light = Light {
        direction: [0.0, 0.0, 1.0],
        color: [1.0; 3],
        ambient: 1.0,
    };
    r.render(&[inst], &[light], &[ViewPose::new(Isometry3::identity())])
        .expect("render");
    let img = r.view(0).expect("view");
    let red = |x, y| {
        let p = img.get_pixel(x, y).0;
        assert!(p[0] > 200 || p[2] > 200, "({x}, {y}) is neither: {p:?}");
        p[0] > 200
    };
    // Quadrant centres: top-right and bottom-left red, the others blue.
    assert!(red(44, 20), "top-right");
    assert!(red(20, 44), "bottom-left");
    assert!(!red(20, 20), "top-left");
    assert!(!red(44, 44), "bottom-right");
}

#[test]
fn instances_outside_a_view_are_culled_and_ones_at_its_edge_are_kept() {
    // A 64×48 pinhole: one cube in front, one behind the camera, one far off to the side, and one
    // whose centre is outside the view but whose corner pokes into it.
    let camera = CameraModel {
        width: 64,
        height: 48,
        fx: 60.0,
        fy: 60.0,
        cx: 31.5,
        cy: 23.5,
        distortion: [0.0; 5],
    };
    let mut r = Renderer::new(RendererDesc {
        meshes: vec![Mesh::cuboid([0.05, 0.05, 0.05])],
        textures: Vec::new(),
        plates: Vec::new(),
        views: vec![ViewSpec::new("pinhole", camera)],
        background: [0.0; 3],
    })
    .expect("renderer");
    let white = [1.0, 1.0, 1.0, 1.0];
    // The view's right edge at z = 0.5 is at x = 32.5 / 60 * 0.5 ≈ 0.271 (plus the world margin).
    let cubes = [
        Isometry3::translation(0.0, 0.0, 0.5),
        Isometry3::translation(0.0, 0.0, -0.5),
        Isometry3::translation(2.0, 0.0, 0.5),
        Isometry3::translation(0.33, 0.0, 0.5),
    ];
    let instances: Vec<Instance> = cubes.iter().map(|p| Instance::new(0, *p, white)).collect();
    let light = Light::default();
    let pose = ViewPose::new(Isometry3::identity());
    let t = r.profile(&instances, &[light], &[pose]).expect("profile");
    assert_eq!(t.triangles, 24, "two cubes of 12 triangles survive");
    r.render(&instances, &[light], &[pose]).expect("render");
    let img = r.view(0).expect("view");
    // The edge cube's corner shows in the rightmost column.
    let lit = (0..48).filter(|&v| img.get_pixel(63, v).0[0] > 0).count();
    assert!(lit > 0, "the cube at the edge was culled");
}

/// A 64×48 pinhole looking down +z, light travelling along +z (from the camera), no ambient.
fn headlight_pinhole(meshes: Vec<Mesh>, camera: CameraModel) -> Renderer {
    Renderer::new(RendererDesc {
        meshes,
        textures: Vec::new(),
        plates: Vec::new(),
        views: vec![ViewSpec::new("pinhole", camera)],
        background: [0.0; 3],
    })
    .expect("renderer")
}

fn small_pinhole(cx: f64) -> CameraModel {
    CameraModel {
        width: 64,
        height: 48,
        fx: 60.0,
        fy: 60.0,
        cx,
        cy: 23.5,
        distortion: [0.0; 5],
    }
}

const HEADLIGHT: Light = Light {
    direction: [0.0, 0.0, 1.0],
    color: [1.0; 3],
    ambient: 0.0,
};

fn centre_gray(r: &mut Renderer, inst: Instance) -> u8 {
    r.render(
        &[inst],
        &[HEADLIGHT],
        &[ViewPose::new(Isometry3::identity())],
    )
    .expect("render");
    r.view(0).expect("view").get_pixel(32, 24).0[0]
}

#[test]
fn closed_meshes_show_their_lit_front_faces_mirrored_or_not() {
    // The cube's face toward the camera has its normal against the light's travel: fully lit. Had
    // culling removed the wrong side, the far face (normal along the light) would show, black.
    let mut r = headlight_pinhole(
        vec![Mesh::cuboid([0.05, 0.05, 0.05]), Mesh::sphere(0.05)],
        small_pinhole(31.5),
    );
    let at = Isometry3::translation(0.0, 0.0, 0.5);
    let white = [1.0, 1.0, 1.0, 1.0];
    assert!(centre_gray(&mut r, Instance::new(0, at, white)) > 250);
    // A mirrored instance flips the winding: drawn two-sided, still lit on the camera's side.
    let mut mirrored = Instance::new(0, at, white);
    mirrored.scale = [-1.0, 1.0, 1.0];
    assert!(centre_gray(&mut r, mirrored) > 250);
    // The sphere's nearest point faces the camera: lit (Lambert, per vertex, within a few DN).
    assert!(centre_gray(&mut r, Instance::new(1, at, white)) > 245);
}

#[test]
fn an_open_surface_seen_from_behind_is_lit_on_the_side_facing_the_camera() {
    // The plane faces +z, away from the camera: two-sided lighting turns its normal toward the
    // camera (against the light), so it is lit, as the same plane facing the camera is.
    let mut r = headlight_pinhole(vec![Mesh::plane(0.1, 0.1)], small_pinhole(31.5));
    let white = [1.0, 1.0, 1.0, 1.0];
    let away = Isometry3::translation(0.0, 0.0, 0.5);
    assert!(centre_gray(&mut r, Instance::new(0, away, white)) > 250);
    let toward = Isometry3::from_parts(
        Translation3::new(0.0, 0.0, 0.5),
        UnitQuaternion::from_scaled_axis(Vector3::new(std::f64::consts::PI, 0.0, 0.0)),
    );
    assert!(centre_gray(&mut r, Instance::new(0, toward, white)) > 250);
}

#[test]
fn a_copied_pinhole_view_matches_the_same_camera_composed() {
    // cx = 31.5 puts the pinhole's pixel centres on world-pass texels (copied); cx = 31.5 with a
    // world pass at twice the focal length goes through the compose pass and its bilinear lookup.
    // Both must show the cube in the same place.
    let cube = Isometry3::from_parts(
        Translation3::new(0.013, -0.007, 0.5),
        UnitQuaternion::from_scaled_axis(Vector3::new(0.3, 0.5, 0.1)),
    );
    let light = Light::default();
    let render = |world_scale: f64| {
        let mut view = ViewSpec::new("pinhole", small_pinhole(31.5));
        view.world_scale = world_scale;
        let mut r = Renderer::new(RendererDesc {
            meshes: vec![Mesh::cuboid([0.05, 0.05, 0.05])],
            textures: Vec::new(),
            plates: Vec::new(),
            views: vec![view],
            background: [0.1, 0.2, 0.3],
        })
        .expect("renderer");
        r.render(
            &[Instance::new(0, cube, [0.9, 0.6, 0.3, 1.0])],
            &[light],
            &[ViewPose::new(Isometry3::identity())],
        )
        .expect("render");
        r.view(0).expect("view")
    };
    let copied = render(1.0);
    let composed = render(2.0);
    let (mut sum, mut big) = (0.0, 0usize);
    for (a, b) in copied.as_raw().iter().zip(composed.as_raw()) {
        let d = (f64::from(*a) - f64::from(*b)).abs();
        sum += d;
        big += usize::from(d > 40.0);
    }
    let mean = sum / copied.as_raw().len() as f64;
    // Only silhouette pixels differ (the supersampled world pass blurs them a little).
    assert!(mean < 2.0, "mean |Δ| {mean} DN");
    assert!(big < 40, "{big} channel values differ by more than 40 DN");
}

#[test]
fn host_and_gpu_compose_give_the_same_views() {
    // A distorted tip view with its print in the world pass, an undistorted pinhole and a sub-ray tip
    // view (always composed on the GPU), rendered once with the host composing and once without.
    let layout = BoardLayout::fingereye_default();
    let family = TagFamily::tag25h9();
    let art = PlateArt::new(&layout, &family, &PrintStyle::default(), 10e-6).expect("plate art");
    let tip = CameraModel::simulated_tip();
    let mut one = ViewSpec::new("tip one sample", tip.clone());
    one.plate = Some(0);
    one.supersample = 1;
    let mut sub = ViewSpec::new("tip sub-rays", tip);
    sub.plate = Some(0);
    sub.supersample = 4;
    let pinhole = ViewSpec::new("pinhole", small_pinhole(31.5));
    let mut r = Renderer::new(RendererDesc {
        meshes: vec![Mesh::cuboid([0.05, 0.05, 0.05])],
        textures: Vec::new(),
        plates: vec![art],
        views: vec![one, pinhole, sub],
        background: [0.3, 0.4, 0.5],
    })
    .expect("renderer");
    let cube = Isometry3::from_parts(
        Translation3::new(0.01, -0.005, 0.5),
        UnitQuaternion::from_scaled_axis(Vector3::new(0.3, 0.5, 0.1)),
    );
    let plate = pose(0.03, -0.02, 0.01, [0.2e-3, -0.15e-3, 10.3e-3]);
    let mut tip_pose = ViewPose::new(Isometry3::translation(0.0, 0.0, 0.49));
    tip_pose.camera_from_plate = Some(plate);
    tip_pose.plate_tint = [0.9, 0.85, 0.8];
    let poses = [tip_pose, ViewPose::new(Isometry3::identity()), tip_pose];
    let inst = [Instance::new(0, cube, [0.9, 0.6, 0.3, 1.0])];
    let mut frame = |host: bool| {
        r.set_host_compose(host);
        assert_eq!(r.host_compose(), host);
        r.render(&inst, &[Light::default()], &poses)
            .expect("render");
        (0..3).map(|i| r.view(i).expect("view")).collect::<Vec<_>>()
    };
    let host = frame(true);
    let gpu = frame(false);
    for (i, (a, b)) in host.iter().zip(&gpu).enumerate() {
        let d: Vec<f64> = a
            .as_raw()
            .iter()
            .zip(b.as_raw())
            .map(|(x, y)| (f64::from(*x) - f64::from(*y)).abs())
            .collect();
        let mean = d.iter().sum::<f64>() / d.len() as f64;
        let max = d.iter().copied().fold(0.0, f64::max);
        println!("view {i}: host vs GPU compose mean |Δ| {mean:.3} DN, max {max}");
        // The host's bilinear weights are 8-bit (1/256 texel: ≤ 0.5 DN across a full-contrast edge)
        // and each of its three lerps and the tint round once: 2 DN at most, well under 1 on average.
        assert!(max <= 2.0 && mean < 0.5, "view {i}: mean {mean}, max {max}");
    }
}
