//! The batched renderer: every view of every environment in one submit. A world pass rasterises each
//! view's scene with a pinhole into its region of a world atlas; a compose pass maps each output pixel
//! through its lens table onto the world pass and blends the see-through tag plate over it; one copy
//! and one map bring the whole output atlas back. On a CPU adapter, views without sub-rays are
//! composed on the host from a readback of the world atlas instead (`cpu_compose`).

use std::sync::mpsc;

use bytemuck::{Pod, Zeroable};
use fingereye_camera::CameraModel;
use image::RgbImage;
use nalgebra::{Isometry3, Matrix3, Matrix4};
use wgpu::util::DeviceExt;

use crate::cpu_compose::{ComposedView, CpuCompose};
use crate::lens::LensTable;
use crate::mesh::{Mesh, Vertex};
use crate::plate::PlateArt;
use crate::RenderError;

/// One camera view, fixed for the renderer's lifetime (its size and lens decide the atlas layout).
#[derive(Clone, Debug, PartialEq)]
pub struct ViewSpec {
    /// Name (for errors and file names).
    pub name: String,
    /// Intrinsics and distortion at the output resolution (OpenCV conventions).
    pub camera: CameraModel,
    /// Environment whose instances this view sees.
    pub env: u32,
    /// Instances of this group are hidden from the view (0: none), e.g. the module the camera is in.
    pub hidden_group: u32,
    /// Plate art (index into the renderer's plates) printed on the plate this view looks through.
    pub plate: Option<u32>,
    /// Sub-rays per pixel axis where the plate is sampled (1 to 8). With 1 the print is instead
    /// drawn in the world pass as a mip-mapped quad and warped through the lens with the world
    /// (much cheaper on a CPU rasteriser; softer edges, corners within about 0.3 px); 2 and up
    /// intersect each sub-ray with the plate in the compose pass (corners within 0.1 px).
    pub supersample: u32,
    /// World pass focal length over the camera's (1: the same sampling density at the centre).
    pub world_scale: f64,
    /// Near and far clip distances (m).
    pub clip: [f32; 2],
}

impl ViewSpec {
    /// A view of environment 0 with no plate, default sampling and clip planes 1 mm to 10 m.
    pub fn new(name: impl Into<String>, camera: CameraModel) -> Self {
        Self {
            name: name.into(),
            camera,
            env: 0,
            hidden_group: 0,
            plate: None,
            supersample: 4,
            world_scale: 1.0,
            clip: [1e-3, 10.0],
        }
    }
}

/// Where a view is this frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ViewPose {
    /// Camera pose in the world; the camera frame is OpenCV's (x right, y down, z forward).
    pub world_from_camera: Isometry3<f64>,
    /// Pose of the plate's tag frame in the camera frame, for views with a plate.
    pub camera_from_plate: Option<Isometry3<f64>>,
    /// Illumination of the print (multiplies its reflectance), per channel.
    pub plate_light: [f32; 3],
    /// Transmission of the plate for the world behind it, per channel.
    pub plate_tint: [f32; 3],
}

impl ViewPose {
    /// A pose with no plate.
    pub fn new(world_from_camera: Isometry3<f64>) -> Self {
        Self {
            world_from_camera,
            camera_from_plate: None,
            plate_light: [1.0; 3],
            plate_tint: [1.0; 3],
        }
    }
}

/// One environment's light: a directional light plus ambient.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Light {
    /// Direction the light travels, world (need not be unit).
    pub direction: [f32; 3],
    /// Colour × intensity (1: white at full scale).
    pub color: [f32; 3],
    /// Ambient fraction in [0, 1].
    pub ambient: f32,
}

impl Default for Light {
    fn default() -> Self {
        Self {
            direction: [0.3, 0.2, -1.0],
            color: [1.0; 3],
            ambient: 0.35,
        }
    }
}

/// One drawn object this frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Instance {
    /// Mesh index.
    pub mesh: u32,
    /// Environment it belongs to.
    pub env: u32,
    /// Visibility group (see [`ViewSpec::hidden_group`]; 0: always visible).
    pub group: u32,
    /// Mesh frame in the world.
    pub world_from_mesh: Isometry3<f64>,
    /// Per-axis scale applied in the mesh frame before the pose.
    pub scale: [f32; 3],
    /// Base colour, linear RGBA (alpha < 1 is drawn blended after the opaque objects).
    pub color: [f32; 4],
    /// Material texture layer, if textured.
    pub texture: Option<u32>,
    /// Texture repeats per metre of surface.
    pub uv_scale: f32,
}

impl Instance {
    /// An opaque, untextured, unscaled instance of `mesh` in environment 0.
    pub fn new(mesh: u32, world_from_mesh: Isometry3<f64>, color: [f32; 4]) -> Self {
        Self {
            mesh,
            env: 0,
            group: 0,
            world_from_mesh,
            scale: [1.0; 3],
            color,
            texture: None,
            uv_scale: 1.0,
        }
    }
}

/// Everything fixed at construction.
#[derive(Clone, Debug, Default)]
pub struct RendererDesc {
    /// Meshes that instances refer to by index.
    pub meshes: Vec<Mesh>,
    /// Material textures (all the same size), as RGBA8 images.
    pub textures: Vec<image::RgbaImage>,
    /// Plate arts that views refer to by index (all rasterised at the same size or smaller).
    pub plates: Vec<PlateArt>,
    /// The views.
    pub views: Vec<ViewSpec>,
    /// Colour of the world where nothing is drawn (linear RGB).
    pub background: [f32; 3],
}

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct GpuInstance {
    m: [[f32; 4]; 3],
    n: [[f32; 3]; 3],
    color: [f32; 4],
    info: [u32; 4],
}

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct WorldUniform {
    view_proj: [[f32; 4]; 4],
    light_dir: [f32; 4],
    light_color: [f32; 4],
    params: [u32; 4],
    /// Plate tag frame to clip space (views whose print is drawn in the world pass).
    plate_clip: [[f32; 4]; 4],
    /// xy: plate-plane position of the texture's (0, 0) corner (m); zw: texture extent (m).
    plate_rect: [f32; 4],
    /// rgb: illumination of the print over the plate tint (the compose pass tints it back); a: layer.
    plate_light: [f32; 4],
    /// xyz: the camera centre (world, m), for two-sided lighting.
    eye: [f32; 4],
}

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct ComposeUniform {
    out_origin: [f32; 4],
    world_origin: [f32; 4],
    world_k: [f32; 4],
    plate_r: [[f32; 4]; 3],
    plate_t: [f32; 4],
    plate_rect: [f32; 4],
    plate_light: [f32; 4],
    plate_tint: [f32; 4],
}

/// Stride of per-view uniforms (the dynamic-offset alignment every adapter accepts).
const UNIFORM_STRIDE: u64 = 256;
/// Widest atlas row before the shelf packer starts a new shelf.
const ATLAS_MAX_WIDTH: u32 = 4096;

/// A mesh's place in the shared vertex and index buffers.
#[derive(Clone, Copy, Debug)]
struct MeshRange {
    /// Radius of the mesh's bounding sphere about its origin (m, before the instance scale).
    radius: f32,
    /// Closed and wound outward ([`Mesh::is_closed`]): its back faces may be culled.
    closed: bool,
    base_vertex: i32,
    first_index: u32,
    index_count: u32,
}

/// A view's fixed layout.
#[derive(Clone, Debug)]
struct ViewLayout {
    out_origin: [u32; 2],
    world_origin: [u32; 2],
    world_k: [f64; 4],
    world_size: [u32; 2],
}

/// Which world pipeline an instance is drawn with; opaque before blended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
enum WorldPipe {
    /// Opaque closed mesh, not mirrored: back faces culled (never visible from outside).
    Culled,
    /// Opaque open or mirrored mesh: both sides drawn, lit on the side facing the camera.
    TwoSided,
    /// Translucent: both sides, blended over what is behind, no depth writes.
    Blended,
}

/// One instanced draw: a mesh, a range of the sorted instance buffer.
#[derive(Clone, Copy, Debug)]
struct Draw {
    mesh: u32,
    first: u32,
    count: u32,
}

/// Timing of the last frames (wall time around submit + readback), s.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RenderStats {
    /// Frames rendered.
    pub frames: u64,
    /// Sum of frame times (s).
    pub total_s: f64,
    /// Longest frame (s).
    pub max_s: f64,
}

/// Wall time of each stage of one frame, from [`Renderer::profile`].
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StageTimes {
    /// Checks, instance sorting and uniform uploads on the CPU (s).
    pub prepare_s: f64,
    /// World pass, submitted alone and waited for (s).
    pub world_s: f64,
    /// Compose pass, submitted alone and waited for (s).
    pub compose_s: f64,
    /// Copy to the readback buffer(s), map, copy out to host memory and compose on the host (s).
    pub readback_s: f64,
    /// Of `readback_s`: composing views on the host ([`Renderer::host_compose`]) (s).
    pub host_compose_s: f64,
    /// Triangles the world pass submits (all views).
    pub triangles: u64,
    /// World-atlas pixels of all views' regions.
    pub world_pixels: u64,
    /// Output pixels of all views.
    pub output_pixels: u64,
}

/// The batched renderer.
pub struct Renderer {
    device: wgpu::Device,
    queue: wgpu::Queue,
    adapter_name: String,
    views: Vec<ViewSpec>,
    layout: Vec<ViewLayout>,
    meshes: Vec<MeshRange>,
    plates: Vec<PlateArt>,
    vertex_buf: wgpu::Buffer,
    index_buf: wgpu::Buffer,
    instance_buf: wgpu::Buffer,
    instance_cap: usize,
    world_uniforms: wgpu::Buffer,
    compose_uniforms: wgpu::Buffer,
    world_bind: wgpu::BindGroup,
    compose_bind: wgpu::BindGroup,
    culled_pipeline: wgpu::RenderPipeline,
    opaque_pipeline: wgpu::RenderPipeline,
    blend_pipeline: wgpu::RenderPipeline,
    compose_pipeline: wgpu::RenderPipeline,
    compose_plain_pipeline: wgpu::RenderPipeline,
    plate_pipeline: wgpu::RenderPipeline,
    world_tex: wgpu::Texture,
    world_view: wgpu::TextureView,
    depth_view: wgpu::TextureView,
    out_tex: wgpu::Texture,
    out_view: wgpu::TextureView,
    readback: wgpu::Buffer,
    out_size: [u32; 2],
    plate_layer: [u32; 2],
    padded_row: u32,
    background: [f32; 3],
    // Reused every frame (no per-frame allocation once warm).
    sorted: Vec<GpuInstance>,
    order: Vec<(u32, WorldPipe, u32, u32)>,
    /// Per sorted instance: its GPU record and its world bounding sphere (centre, radius).
    candidates: Vec<(GpuInstance, [f64; 4])>,
    /// (view, pipeline, draw), sorted by view: the instances each view keeps after culling.
    view_draws: Vec<(u32, WorldPipe, Draw)>,
    atlas: Vec<u8>,
    world_bytes: Vec<u8>,
    compose_bytes: Vec<u8>,
    stats: RenderStats,
    frame_triangles: u64,
    /// Per view: the print is drawn in the world pass (one sample per pixel) rather than by
    /// sub-rays in the compose pass.
    world_plate: Vec<bool>,
    /// Per view: an undistorted pinhole whose world pass is its output pixel for pixel (at an
    /// integer offset), copied into the output atlas instead of composed.
    pinhole_copy: Vec<Option<[u32; 2]>>,
    lens_tables: Vec<LensTable>,
    world_size: [u32; 2],
    /// Views without sub-rays composed on the host from a readback of the world atlas.
    host: Option<HostCompose>,
    /// Per view: this frame's tint of the world (the plate's, or 1).
    tints: Vec<[f32; 3]>,
    last_host_compose_s: f64,
}

/// What composing on the host needs: the taps, which views they cover, the world readback.
struct HostCompose {
    taps: CpuCompose,
    views: Vec<bool>,
    world_readback: wgpu::Buffer,
    world_pitch: u32,
}

/// The offset of an undistorted pinhole view's output inside its world pass when the two share
/// focal lengths and pixel centres at an integer offset (so the world pass is the output, pixel
/// for pixel); `None` for views that need the compose pass.
fn pinhole_offset(v: &ViewSpec, t: &LensTable) -> Option<[u32; 2]> {
    let c = &v.camera;
    let exact = |a: f64, b: f64| (a - b).abs() <= 1e-9 * a.abs().max(1.0);
    if v.plate.is_some()
        || c.distortion.iter().any(|d| *d != 0.0)
        || !exact(t.world_k[0], c.fx)
        || !exact(t.world_k[1], c.fy)
        || t.rays.chunks_exact(4).any(|r| r[2] < 0.5)
    {
        return None;
    }
    let mut off = [0u32; 2];
    for (k, (cw, co)) in [(t.world_k[2], c.cx), (t.world_k[3], c.cy)]
        .into_iter()
        .enumerate()
    {
        let d = cw - co;
        if !(d >= 0.0) || !exact(d, d.round()) {
            return None;
        }
        off[k] = d.round() as u32;
    }
    (off[0] + c.width <= t.world_size[0] && off[1] + c.height <= t.world_size[1]).then_some(off)
}

/// The texel at `origin` of `texture`'s first mip level, as a copy's end.
fn texel_at(texture: &wgpu::Texture, origin: [u32; 2]) -> wgpu::TexelCopyTextureInfo<'_> {
    wgpu::TexelCopyTextureInfo {
        texture,
        mip_level: 0,
        origin: wgpu::Origin3d {
            x: origin[0],
            y: origin[1],
            z: 0,
        },
        aspect: wgpu::TextureAspect::All,
    }
}

/// Copies the `size` texels of `texture` at `origin` into `buffer`, where rows are `pitch` bytes apart
/// and the region sits at the same place as in the texture.
fn copy_region(
    encoder: &mut wgpu::CommandEncoder,
    texture: &wgpu::Texture,
    origin: [u32; 2],
    size: [u32; 2],
    buffer: &wgpu::Buffer,
    pitch: u32,
) {
    let [x, y] = origin;
    encoder.copy_texture_to_buffer(
        texel_at(texture, origin),
        wgpu::TexelCopyBufferInfo {
            buffer,
            layout: wgpu::TexelCopyBufferLayout {
                offset: u64::from(y) * u64::from(pitch) + u64::from(x) * 4,
                bytes_per_row: Some(pitch),
                rows_per_image: Some(size[1]),
            },
        },
        wgpu::Extent3d {
            width: size[0],
            height: size[1],
            depth_or_array_layers: 1,
        },
    );
}

/// Packs rectangles into shelves no wider than [`ATLAS_MAX_WIDTH`]: origins and the atlas size.
fn shelf_pack(sizes: &[[u32; 2]]) -> ([u32; 2], Vec<[u32; 2]>) {
    let (mut x, mut y, mut shelf_h, mut w) = (0u32, 0u32, 0u32, 1u32);
    let mut origins = Vec::with_capacity(sizes.len());
    for s in sizes {
        if x > 0 && x + s[0] > ATLAS_MAX_WIDTH {
            y += shelf_h;
            x = 0;
            shelf_h = 0;
        }
        origins.push([x, y]);
        x += s[0];
        w = w.max(x);
        shelf_h = shelf_h.max(s[1]);
    }
    ([w, (y + shelf_h).max(1)], origins)
}

/// The world-pass projection of a view: camera (OpenCV) frame to clip space, for its viewport.
fn projection(k: [f64; 4], size: [u32; 2], clip: [f32; 2]) -> Matrix4<f64> {
    let (w, h) = (f64::from(size[0]), f64::from(size[1]));
    let (near, far) = (f64::from(clip[0]), f64::from(clip[1]));
    let a = far / (far - near);
    let b = -far * near / (far - near);
    // Pixel centre (i, j) at integer coordinates ↔ viewport position i + 0.5.
    Matrix4::new(
        2.0 * k[0] / w,
        0.0,
        2.0 * (k[2] + 0.5) / w - 1.0,
        0.0,
        0.0,
        -2.0 * k[1] / h,
        1.0 - 2.0 * (k[3] + 0.5) / h,
        0.0,
        0.0,
        0.0,
        a,
        b,
        0.0,
        0.0,
        1.0,
        0.0,
    )
}

fn mat4_cols(m: &Matrix4<f64>) -> [[f32; 4]; 4] {
    let mut out = [[0f32; 4]; 4];
    for c in 0..4 {
        for r in 0..4 {
            out[c][r] = m[(r, c)] as f32;
        }
    }
    out
}

/// Inward unit normals of the four side planes (through the camera centre) of a world-pass pinhole
/// `k` over `size` px, widened by one pixel: a point is inside when every dot product is >= 0.
fn frustum_planes(k: [f64; 4], size: [u32; 2]) -> [[f64; 3]; 4] {
    let lo = [(-1.5 - k[2]) / k[0], (-1.5 - k[3]) / k[1]];
    let hi = [
        (f64::from(size[0]) + 0.5 - k[2]) / k[0],
        (f64::from(size[1]) + 0.5 - k[3]) / k[1],
    ];
    let unit = |n: [f64; 3]| {
        let l = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
        [n[0] / l, n[1] / l, n[2] / l]
    };
    [
        unit([1.0, 0.0, -lo[0]]),
        unit([-1.0, 0.0, hi[0]]),
        unit([0.0, 1.0, -lo[1]]),
        unit([0.0, -1.0, hi[1]]),
    ]
}

fn finite_pose(p: &Isometry3<f64>) -> bool {
    p.translation.vector.iter().all(|v| v.is_finite())
        && p.rotation.coords.iter().all(|v| v.is_finite())
}

impl Renderer {
    /// Opens the first suitable adapter (Vulkan, then GL; `WGPU_BACKEND` overrides) and uploads
    /// meshes, textures, plates and the views' lens tables.
    pub fn new(desc: RendererDesc) -> Result<Self, RenderError> {
        validate(&desc)?;
        let adapter = open_adapter()?;
        let info = adapter.get_info();
        let adapter_name = format!("{} ({:?})", info.name, info.backend);
        tracing::info!("render adapter: {adapter_name}");
        let limits = adapter.limits();
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("fingereye-render"),
            required_features: wgpu::Features::empty(),
            required_limits: limits.clone(),
            experimental_features: wgpu::ExperimentalFeatures::disabled(),
            memory_hints: wgpu::MemoryHints::Performance,
            trace: wgpu::Trace::Off,
        }))
        .map_err(RenderError::NoDevice)?;

        let atlas = atlas_layout(&desc.views, limits.max_texture_dimension_2d)?;
        let geometry = upload_geometry(&device, &desc.meshes);
        let material_view = material_textures(&device, &queue, &desc.textures);
        let (plate_view, plate_layer) = plate_textures(&device, &queue, &desc.plates);
        let lut_view = lens_table_texture(&device, &queue, &atlas);
        let targets = render_targets(&device, atlas.world_size, atlas.out_size);
        let bind = bindings(
            &device,
            desc.views.len(),
            &PassInputs {
                material_view: &material_view,
                plate_view: &plate_view,
                world_view: &targets.world_view,
                lut_view: &lut_view,
            },
        );
        let pipes = pipelines(&device, &bind);

        let world_plate = desc
            .views
            .iter()
            .map(|v| v.plate.is_some() && v.supersample == 1)
            .collect();
        let pinhole_copy = desc
            .views
            .iter()
            .zip(&atlas.tables)
            .map(|(v, t)| pinhole_offset(v, t))
            .collect();
        let nviews = desc.views.len();
        let AtlasLayout {
            tables,
            layout,
            out_size,
            world_size,
        } = atlas;
        let mut renderer = Self {
            device,
            queue,
            adapter_name,
            views: desc.views,
            layout,
            meshes: geometry.meshes,
            plates: desc.plates,
            vertex_buf: geometry.vertex_buf,
            index_buf: geometry.index_buf,
            instance_buf: geometry.instance_buf,
            instance_cap: geometry.instance_cap,
            world_uniforms: bind.world_uniforms,
            compose_uniforms: bind.compose_uniforms,
            world_bind: bind.world_bind,
            compose_bind: bind.compose_bind,
            culled_pipeline: pipes.culled,
            opaque_pipeline: pipes.opaque,
            blend_pipeline: pipes.blend,
            compose_pipeline: pipes.compose,
            compose_plain_pipeline: pipes.compose_plain,
            plate_pipeline: pipes.plate,
            world_tex: targets.world_tex,
            world_view: targets.world_view,
            depth_view: targets.depth_view,
            out_tex: targets.out_tex,
            out_view: targets.out_view,
            readback: targets.readback,
            out_size,
            plate_layer,
            padded_row: targets.padded_row,
            background: desc.background,
            sorted: Vec::new(),
            order: Vec::new(),
            candidates: Vec::new(),
            view_draws: Vec::new(),
            atlas: vec![0; (out_size[0] * out_size[1] * 4) as usize],
            world_bytes: Vec::new(),
            compose_bytes: Vec::new(),
            stats: RenderStats::default(),
            frame_triangles: 0,
            world_plate,
            pinhole_copy,
            lens_tables: tables,
            world_size,
            host: None,
            tints: vec![[1.0; 3]; nviews],
            last_host_compose_s: 0.0,
        };
        // On a CPU adapter the host composes faster than the rasteriser; FINGEREYE_COMPOSE=gpu|host
        // overrides the choice.
        let host = match std::env::var("FINGEREYE_COMPOSE").as_deref() {
            Ok("gpu") => false,
            Ok("host") => true,
            _ => info.device_type == wgpu::DeviceType::Cpu,
        };
        renderer.set_host_compose(host);
        Ok(renderer)
    }

    /// Whether views without sub-rays are composed on the host (from a readback of the world atlas)
    /// rather than by the compose pass.
    pub fn host_compose(&self) -> bool {
        self.host.is_some()
    }

    /// Composes views without sub-rays on the host (`true`) or in the compose pass (`false`). The
    /// default is the host on a CPU adapter (lavapipe), the compose pass on a GPU. Both give the same
    /// images within 2 DN (the host's bilinear weights are 8-bit).
    pub fn set_host_compose(&mut self, on: bool) {
        if !on {
            self.host = None;
            return;
        }
        let views: Vec<bool> = self
            .views
            .iter()
            .enumerate()
            .map(|(i, v)| v.plate.is_none() || self.world_plate[i])
            .collect();
        let composed: Vec<ComposedView<'_>> = views
            .iter()
            .enumerate()
            .filter(|(_, on)| **on)
            .map(|(i, _)| ComposedView {
                view: i as u32,
                table: &self.lens_tables[i],
                out_origin: self.layout[i].out_origin,
                world_origin: self.layout[i].world_origin,
                copy_offset: self.pinhole_copy[i],
            })
            .collect();
        let world_pitch = (self.world_size[0] * 4).div_ceil(256) * 256;
        let taps = CpuCompose::new(&composed, self.world_size, world_pitch, self.out_size[1]);
        if taps.is_empty() {
            self.host = None;
            return;
        }
        let world_readback = self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("world readback"),
            size: u64::from(world_pitch) * u64::from(self.world_size[1]),
            usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
            mapped_at_creation: false,
        });
        self.host = Some(HostCompose {
            taps,
            views,
            world_readback,
            world_pitch,
        });
    }

    /// Whether view `i` is composed on the host this frame.
    fn on_host(&self, i: usize) -> bool {
        self.host.as_ref().is_some_and(|h| h.views[i])
    }

    /// Whether any view's pixels come from the output atlas (composed or copied on the GPU).
    fn needs_output_readback(&self) -> bool {
        (0..self.views.len()).any(|i| !self.on_host(i))
    }

    /// The adapter in use (e.g. "llvmpipe (LLVM 15.0.6, 256 bits) (Vulkan)").
    pub fn adapter_name(&self) -> &str {
        &self.adapter_name
    }

    /// The views, in the order given at construction.
    pub fn views(&self) -> &[ViewSpec] {
        &self.views
    }

    /// Frame timing so far.
    pub fn stats(&self) -> RenderStats {
        self.stats
    }

    /// Renders one frame of every view: `instances` of all environments, `lights` per environment,
    /// `poses` per view. The result stays in the renderer until the next call (see [`Renderer::view`]).
    pub fn render(
        &mut self,
        instances: &[Instance],
        lights: &[Light],
        poses: &[ViewPose],
    ) -> Result<(), RenderError> {
        let start = std::time::Instant::now();
        self.prepare(instances, lights, poses)?;
        let mut encoder = self
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("frame"),
            });
        self.encode_world(&mut encoder);
        self.encode_compose(&mut encoder);
        self.encode_copy(&mut encoder);
        self.queue.submit([encoder.finish()]);
        self.read_back()?;
        let dt = start.elapsed().as_secs_f64();
        self.stats.frames += 1;
        self.stats.total_s += dt;
        self.stats.max_s = self.stats.max_s.max(dt);
        Ok(())
    }

    /// Renders one frame like [`Renderer::render`] but as one submit per stage, waiting for each, and
    /// reports the wall time of every stage (for benchmarks; the split adds a little sync cost).
    pub fn profile(
        &mut self,
        instances: &[Instance],
        lights: &[Light],
        poses: &[ViewPose],
    ) -> Result<StageTimes, RenderError> {
        let mut t = StageTimes::default();
        let start = std::time::Instant::now();
        self.prepare(instances, lights, poses)?;
        t.prepare_s = start.elapsed().as_secs_f64();
        for stage in 0..3 {
            let s = std::time::Instant::now();
            let mut encoder = self
                .device
                .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                    label: Some("profiled stage"),
                });
            match stage {
                0 => self.encode_world(&mut encoder),
                1 => self.encode_compose(&mut encoder),
                _ => self.encode_copy(&mut encoder),
            }
            self.queue.submit([encoder.finish()]);
            if stage < 2 {
                self.device
                    .poll(wgpu::PollType::wait_indefinitely())
                    .map_err(gpu_op("waiting for a stage"))?;
            } else {
                self.read_back()?;
                t.host_compose_s = self.last_host_compose_s;
            }
            let dt = s.elapsed().as_secs_f64();
            match stage {
                0 => t.world_s = dt,
                1 => t.compose_s = dt,
                _ => t.readback_s = dt,
            }
        }
        t.triangles = self.frame_triangles;
        t.world_pixels = self
            .layout
            .iter()
            .map(|l| u64::from(l.world_size[0]) * u64::from(l.world_size[1]))
            .sum();
        t.output_pixels = self
            .views
            .iter()
            .map(|v| u64::from(v.camera.width) * u64::from(v.camera.height))
            .sum();
        Ok(t)
    }

    /// Checks a frame's inputs and uploads its instances and uniforms.
    fn prepare(
        &mut self,
        instances: &[Instance],
        lights: &[Light],
        poses: &[ViewPose],
    ) -> Result<(), RenderError> {
        if poses.len() != self.views.len() {
            return Err(RenderError::Input(format!(
                "{} view poses for {} views",
                poses.len(),
                self.views.len()
            )));
        }
        for (v, p) in self.views.iter().zip(poses) {
            if lights.len() <= v.env as usize {
                return Err(RenderError::Input(format!(
                    "view {} is in environment {} but only {} lights were given",
                    v.name,
                    v.env,
                    lights.len()
                )));
            }
            if !finite_pose(&p.world_from_camera)
                || p.camera_from_plate.is_some_and(|c| !finite_pose(&c))
            {
                return Err(RenderError::Input(format!(
                    "view {} has a non-finite pose",
                    v.name
                )));
            }
            if v.plate.is_some() != p.camera_from_plate.is_some() {
                return Err(RenderError::Input(format!(
                    "view {}: a plate pose is needed exactly when the view has a plate",
                    v.name
                )));
            }
        }
        self.upload_instances(instances, poses)?;
        self.write_uniforms(lights, poses);
        self.frame_triangles = self
            .view_draws
            .iter()
            .map(|(_, _, d)| {
                u64::from(self.meshes[d.mesh as usize].index_count / 3) * u64::from(d.count)
            })
            .sum();
        Ok(())
    }

    /// The world pass: every view's instances into its region of the world atlas.
    fn encode_world(&self, encoder: &mut wgpu::CommandEncoder) {
        {
            let bg = self.background;
            let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("world"),
                color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                    view: &self.world_view,
                    depth_slice: None,
                    resolve_target: None,
                    ops: wgpu::Operations {
                        load: wgpu::LoadOp::Clear(wgpu::Color {
                            r: f64::from(bg[0]),
                            g: f64::from(bg[1]),
                            b: f64::from(bg[2]),
                            a: 1.0,
                        }),
                        store: wgpu::StoreOp::Store,
                    },
                })],
                depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                    view: &self.depth_view,
                    depth_ops: Some(wgpu::Operations {
                        load: wgpu::LoadOp::Clear(1.0),
                        store: wgpu::StoreOp::Discard,
                    }),
                    stencil_ops: None,
                }),
                timestamp_writes: None,
                occlusion_query_set: None,
                multiview_mask: None,
            });
            pass.set_vertex_buffer(0, self.vertex_buf.slice(..));
            pass.set_vertex_buffer(1, self.instance_buf.slice(..));
            pass.set_index_buffer(self.index_buf.slice(..), wgpu::IndexFormat::Uint32);
            for (vi, l) in self.layout.iter().enumerate() {
                pass.set_viewport(
                    l.world_origin[0] as f32,
                    l.world_origin[1] as f32,
                    l.world_size[0] as f32,
                    l.world_size[1] as f32,
                    0.0,
                    1.0,
                );
                pass.set_scissor_rect(
                    l.world_origin[0],
                    l.world_origin[1],
                    l.world_size[0],
                    l.world_size[1],
                );
                let offset = (vi as u64 * UNIFORM_STRIDE) as u32;
                pass.set_bind_group(0, &self.world_bind, &[offset]);
                let mut bound = None;
                for (view, pipe, d) in &self.view_draws {
                    if *view != vi as u32 {
                        continue;
                    }
                    if bound != Some(*pipe) {
                        pass.set_pipeline(match pipe {
                            WorldPipe::Culled => &self.culled_pipeline,
                            WorldPipe::TwoSided => &self.opaque_pipeline,
                            WorldPipe::Blended => &self.blend_pipeline,
                        });
                        bound = Some(*pipe);
                    }
                    let m = self.meshes[d.mesh as usize];
                    pass.draw_indexed(
                        m.first_index..m.first_index + m.index_count,
                        m.base_vertex,
                        d.first..d.first + d.count,
                    );
                }
                if self.world_plate[vi] {
                    pass.set_pipeline(&self.plate_pipeline);
                    pass.draw(0..4, 0..1);
                }
            }
        }
    }

    /// The compose pass: lens tables and plates onto the output atlas (views not composed on the host).
    fn encode_compose(&self, encoder: &mut wgpu::CommandEncoder) {
        if !self.needs_output_readback() {
            return;
        }
        {
            let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("compose"),
                color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                    view: &self.out_view,
                    depth_slice: None,
                    resolve_target: None,
                    ops: wgpu::Operations {
                        load: wgpu::LoadOp::Clear(wgpu::Color::BLACK),
                        store: wgpu::StoreOp::Store,
                    },
                })],
                depth_stencil_attachment: None,
                timestamp_writes: None,
                occlusion_query_set: None,
                multiview_mask: None,
            });
            let mut bound = None;
            for (vi, (v, l)) in self.views.iter().zip(&self.layout).enumerate() {
                if self.pinhole_copy[vi].is_some() || self.on_host(vi) {
                    continue;
                }
                let sub_rays = v.plate.is_some() && !self.world_plate[vi];
                if bound != Some(sub_rays) {
                    pass.set_pipeline(if sub_rays {
                        &self.compose_pipeline
                    } else {
                        &self.compose_plain_pipeline
                    });
                    bound = Some(sub_rays);
                }
                let (w, h) = (v.camera.width, v.camera.height);
                pass.set_viewport(
                    l.out_origin[0] as f32,
                    l.out_origin[1] as f32,
                    w as f32,
                    h as f32,
                    0.0,
                    1.0,
                );
                pass.set_scissor_rect(l.out_origin[0], l.out_origin[1], w, h);
                let offset = (vi as u64 * UNIFORM_STRIDE) as u32;
                pass.set_bind_group(0, &self.compose_bind, &[offset]);
                pass.draw(0..3, 0..1);
            }
        }
        for (vi, (v, l)) in self.views.iter().zip(&self.layout).enumerate() {
            let Some(off) = self.pinhole_copy[vi].filter(|_| !self.on_host(vi)) else {
                continue;
            };
            encoder.copy_texture_to_texture(
                texel_at(
                    &self.world_tex,
                    [l.world_origin[0] + off[0], l.world_origin[1] + off[1]],
                ),
                texel_at(&self.out_tex, l.out_origin),
                wgpu::Extent3d {
                    width: v.camera.width,
                    height: v.camera.height,
                    depth_or_array_layers: 1,
                },
            );
        }
    }

    /// The copies into the readback buffers: the output atlas where any view is composed or copied on
    /// the GPU, the world atlas where any is composed on the host.
    fn encode_copy(&self, encoder: &mut wgpu::CommandEncoder) {
        if self.needs_output_readback() {
            copy_region(
                encoder,
                &self.out_tex,
                [0, 0],
                self.out_size,
                &self.readback,
                self.padded_row,
            );
        }
        // Only the world regions of the host's views, each where it sits in the atlas.
        if let Some(h) = &self.host {
            for (l, _) in self.layout.iter().zip(&h.views).filter(|(_, on)| **on) {
                copy_region(
                    encoder,
                    &self.world_tex,
                    l.world_origin,
                    l.world_size,
                    &h.world_readback,
                    h.world_pitch,
                );
            }
        }
    }

    /// Maps the readback buffers once the GPU is done, copies the output atlas out and composes the
    /// host's views from the world atlas.
    fn read_back(&mut self) -> Result<(), RenderError> {
        let out_needed = self.needs_output_readback();
        // One channel for both maps: each callback sends its result, so waiting needs no list.
        let buffers = [
            out_needed.then_some(&self.readback),
            self.host.as_ref().map(|h| &h.world_readback),
        ];
        let (tx, rx) = mpsc::channel();
        let mut mapping = 0;
        for b in buffers.into_iter().flatten() {
            let tx = tx.clone();
            b.slice(..).map_async(wgpu::MapMode::Read, move |r| {
                let _ = tx.send(r);
            });
            mapping += 1;
        }
        // Only the callbacks hold senders now: a callback dropped unrun ends the wait with an error.
        drop(tx);
        self.device
            .poll(wgpu::PollType::wait_indefinitely())
            .map_err(gpu_op("waiting for the frame"))?;
        for _ in 0..mapping {
            rx.recv()
                .map_err(gpu_op("readback callback lost"))?
                .map_err(gpu_op("mapping a readback buffer"))?;
        }
        let row = (self.out_size[0] * 4) as usize;
        if out_needed {
            let data = self
                .readback
                .slice(..)
                .get_mapped_range()
                .map_err(gpu_op("reading the readback buffer"))?;
            for (y, out) in self.atlas.chunks_exact_mut(row).enumerate() {
                let s = y * self.padded_row as usize;
                out.copy_from_slice(&data[s..s + row]);
            }
        }
        if let Some(h) = &self.host {
            let t = std::time::Instant::now();
            let data = h
                .world_readback
                .slice(..)
                .get_mapped_range()
                .map_err(gpu_op("reading the world readback"))?;
            h.taps.run(&data, &self.tints, &mut self.atlas, row);
            self.last_host_compose_s = t.elapsed().as_secs_f64();
        }
        if out_needed {
            self.readback.unmap();
        }
        if let Some(h) = &self.host {
            h.world_readback.unmap();
        }
        Ok(())
    }

    /// Sorts this frame's instances by (environment, blended, mesh), culls each view's against its
    /// world-pass frustum (bounding spheres) and hidden group, and records one instanced draw per run
    /// of a view's survivors.
    fn upload_instances(
        &mut self,
        instances: &[Instance],
        poses: &[ViewPose],
    ) -> Result<(), RenderError> {
        self.order.clear();
        for (i, inst) in instances.iter().enumerate() {
            if inst.mesh as usize >= self.meshes.len() {
                return Err(RenderError::Input(format!(
                    "instance {i} uses mesh {} of {}",
                    inst.mesh,
                    self.meshes.len()
                )));
            }
            if !finite_pose(&inst.world_from_mesh)
                || !inst.scale.iter().all(|s| s.is_finite() && *s != 0.0)
            {
                return Err(RenderError::Input(format!(
                    "instance {i} has a non-finite pose or a zero scale"
                )));
            }
            let mirrored = inst.scale.iter().filter(|s| **s < 0.0).count() % 2 == 1;
            let pipe = if inst.color[3] < 0.999 {
                WorldPipe::Blended
            } else if self.meshes[inst.mesh as usize].closed && !mirrored {
                WorldPipe::Culled
            } else {
                WorldPipe::TwoSided
            };
            self.order.push((inst.env, pipe, inst.mesh, i as u32));
        }
        self.order.sort_unstable();
        self.candidates.clear();
        for &(_, pipe, mesh, i) in &self.order {
            let inst = &instances[i as usize];
            let r = inst.world_from_mesh.rotation.to_rotation_matrix();
            let s = inst.scale;
            let rs = r.matrix()
                * Matrix3::from_diagonal(&nalgebra::Vector3::new(
                    f64::from(s[0]),
                    f64::from(s[1]),
                    f64::from(s[2]),
                ));
            let t = inst.world_from_mesh.translation.vector;
            let nm = r.matrix()
                * Matrix3::from_diagonal(&nalgebra::Vector3::new(
                    1.0 / f64::from(s[0]),
                    1.0 / f64::from(s[1]),
                    1.0 / f64::from(s[2]),
                ));
            let mut m = [[0f32; 4]; 3];
            let mut n = [[0f32; 3]; 3];
            for row in 0..3 {
                for c in 0..3 {
                    m[row][c] = rs[(row, c)] as f32;
                    n[row][c] = nm[(row, c)] as f32;
                }
                m[row][3] = t[row] as f32;
            }
            let layer = inst.texture.map_or(0, |t| t + 1);
            let smax = s.iter().fold(0f32, |a, b| a.max(b.abs()));
            let radius = f64::from(self.meshes[mesh as usize].radius * smax) * 1.001 + 1e-6;
            self.candidates.push((
                GpuInstance {
                    m,
                    n,
                    color: inst.color,
                    info: [
                        inst.group,
                        layer,
                        inst.uv_scale.to_bits(),
                        u32::from(pipe != WorldPipe::Culled),
                    ],
                },
                [t.x, t.y, t.z, radius],
            ));
        }
        self.sorted.clear();
        self.view_draws.clear();
        for (vi, ((v, l), p)) in self.views.iter().zip(&self.layout).zip(poses).enumerate() {
            let camera_from_world = p.world_from_camera.inverse();
            let planes = frustum_planes(l.world_k, l.world_size);
            for (k, &(env, pipe, mesh, _)) in self.order.iter().enumerate() {
                if env != v.env {
                    continue;
                }
                let (gpu, sphere) = &self.candidates[k];
                if v.hidden_group != 0 && gpu.info[0] == v.hidden_group {
                    continue;
                }
                let c = camera_from_world * nalgebra::Point3::new(sphere[0], sphere[1], sphere[2]);
                let r = sphere[3];
                if c.z + r < f64::from(v.clip[0])
                    || c.z - r > f64::from(v.clip[1])
                    || planes
                        .iter()
                        .any(|n| n[0] * c.x + n[1] * c.y + n[2] * c.z < -r)
                {
                    continue;
                }
                let first = self.sorted.len() as u32;
                self.sorted.push(*gpu);
                match self.view_draws.last_mut() {
                    Some((w, b, d))
                        if *w == vi as u32
                            && *b == pipe
                            && d.mesh == mesh
                            && d.first + d.count == first =>
                    {
                        d.count += 1
                    }
                    _ => self.view_draws.push((
                        vi as u32,
                        pipe,
                        Draw {
                            mesh,
                            first,
                            count: 1,
                        },
                    )),
                }
            }
        }
        if self.sorted.len() > self.instance_cap {
            self.instance_cap = self.sorted.len().next_power_of_two();
            self.instance_buf = make_instance_buffer(&self.device, self.instance_cap);
        }
        if !self.sorted.is_empty() {
            self.queue
                .write_buffer(&self.instance_buf, 0, bytemuck::cast_slice(&self.sorted));
        }
        Ok(())
    }

    fn write_uniforms(&mut self, lights: &[Light], poses: &[ViewPose]) {
        let n = self.views.len();
        let mut world = std::mem::take(&mut self.world_bytes);
        let mut compose = std::mem::take(&mut self.compose_bytes);
        world.clear();
        world.resize(n * UNIFORM_STRIDE as usize, 0);
        compose.clear();
        compose.resize(n * UNIFORM_STRIDE as usize, 0);
        let inv_world = {
            let (mut w, mut h) = (1u32, 1u32);
            for l in &self.layout {
                w = w.max(l.world_origin[0] + l.world_size[0]);
                h = h.max(l.world_origin[1] + l.world_size[1]);
            }
            [1.0 / w as f32, 1.0 / h as f32]
        };
        for (i, ((v, l), p)) in self.views.iter().zip(&self.layout).zip(poses).enumerate() {
            let light = lights[v.env as usize];
            let camera_from_world = p.world_from_camera.inverse().to_homogeneous();
            let vp = projection(l.world_k, l.world_size, v.clip) * camera_from_world;
            let d = light.direction;
            let norm = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt().max(1e-9);
            let wu = WorldUniform {
                view_proj: mat4_cols(&vp),
                light_dir: [d[0] / norm, d[1] / norm, d[2] / norm, 0.0],
                light_color: [
                    light.color[0],
                    light.color[1],
                    light.color[2],
                    light.ambient,
                ],
                params: [v.hidden_group, 0, 0, 0],
                plate_clip: [[0.0; 4]; 4],
                plate_rect: [0.0; 4],
                plate_light: [0.0; 4],
                eye: {
                    let e = p.world_from_camera.translation.vector;
                    [e.x as f32, e.y as f32, e.z as f32, 1.0]
                },
            };
            let mut wu = wu;
            if let (true, Some(art), Some(c)) = (
                self.world_plate[i],
                v.plate.and_then(|k| self.plates.get(k as usize)),
                p.camera_from_plate,
            ) {
                let pc = projection(l.world_k, l.world_size, v.clip) * c.to_homogeneous();
                wu.plate_clip = mat4_cols(&pc);
                wu.plate_rect = [
                    art.origin[0] as f32,
                    art.origin[1] as f32,
                    (f64::from(self.plate_layer[0]) * art.texel) as f32,
                    (f64::from(self.plate_layer[1]) * art.texel) as f32,
                ];
                // The compose pass tints the whole world region, print included.
                let t = p.plate_tint.map(|x| x.max(1e-3));
                wu.plate_light = [
                    p.plate_light[0] / t[0],
                    p.plate_light[1] / t[1],
                    p.plate_light[2] / t[2],
                    v.plate.unwrap_or(0) as f32,
                ];
            }
            let s = i * UNIFORM_STRIDE as usize;
            world[s..s + std::mem::size_of::<WorldUniform>()]
                .copy_from_slice(bytemuck::bytes_of(&wu));
            let mut cu = ComposeUniform {
                out_origin: [
                    l.out_origin[0] as f32,
                    l.out_origin[1] as f32,
                    v.camera.width as f32,
                    v.camera.height as f32,
                ],
                world_origin: [
                    l.world_origin[0] as f32,
                    l.world_origin[1] as f32,
                    inv_world[0],
                    inv_world[1],
                ],
                world_k: l.world_k.map(|x| x as f32),
                plate_r: [[0.0; 4]; 3],
                plate_t: [0.0; 4],
                plate_rect: [0.0; 4],
                plate_light: [
                    p.plate_light[0],
                    p.plate_light[1],
                    p.plate_light[2],
                    v.supersample as f32,
                ],
                plate_tint: if v.plate.is_some() {
                    [p.plate_tint[0], p.plate_tint[1], p.plate_tint[2], 0.0]
                } else {
                    [1.0, 1.0, 1.0, 0.0]
                },
            };
            self.tints[i] = [cu.plate_tint[0], cu.plate_tint[1], cu.plate_tint[2]];
            if let (false, Some(art), Some(c)) = (
                self.world_plate[i],
                v.plate.and_then(|k| self.plates.get(k as usize)),
                p.camera_from_plate,
            ) {
                let rt = c.rotation.to_rotation_matrix().matrix().transpose();
                let rtt = rt * c.translation.vector;
                for row in 0..3 {
                    for col in 0..3 {
                        cu.plate_r[row][col] = rt[(row, col)] as f32;
                    }
                }
                cu.plate_r[0][3] = 1.0;
                cu.plate_t = [
                    rtt.x as f32,
                    rtt.y as f32,
                    rtt.z as f32,
                    v.plate.unwrap_or(0) as f32,
                ];
                // The art fills the layer's top-left corner; the layer may be larger.
                let e = [
                    f64::from(self.plate_layer[0]) * art.texel,
                    f64::from(self.plate_layer[1]) * art.texel,
                ];
                cu.plate_rect = [
                    art.origin[0] as f32,
                    art.origin[1] as f32,
                    (1.0 / e[0]) as f32,
                    (1.0 / e[1]) as f32,
                ];
            }
            compose[s..s + std::mem::size_of::<ComposeUniform>()]
                .copy_from_slice(bytemuck::bytes_of(&cu));
        }
        self.queue.write_buffer(&self.world_uniforms, 0, &world);
        self.queue.write_buffer(&self.compose_uniforms, 0, &compose);
        self.world_bytes = world;
        self.compose_bytes = compose;
    }

    /// The last frame's output atlas (RGBA8, row-major) and its size.
    pub fn atlas(&self) -> (&[u8], [u32; 2]) {
        (&self.atlas, self.out_size)
    }

    /// Copies view `i` of the last frame into `out` as packed RGB8 (resized to fit).
    pub fn view_into(&self, i: usize, out: &mut Vec<u8>) -> Result<[u32; 2], RenderError> {
        let (v, l) = self
            .views
            .get(i)
            .zip(self.layout.get(i))
            .ok_or_else(|| RenderError::Input(format!("no view {i}")))?;
        let (w, h) = (v.camera.width as usize, v.camera.height as usize);
        out.clear();
        out.reserve(w * h * 3);
        let stride = self.out_size[0] as usize * 4;
        for y in 0..h {
            let s = (l.out_origin[1] as usize + y) * stride + l.out_origin[0] as usize * 4;
            for px in self.atlas[s..s + w * 4].chunks_exact(4) {
                out.extend_from_slice(&px[..3]);
            }
        }
        Ok([w as u32, h as u32])
    }

    /// View `i` of the last frame as an RGB image.
    pub fn view(&self, i: usize) -> Result<RgbImage, RenderError> {
        let mut buf = Vec::new();
        let [w, h] = self.view_into(i, &mut buf)?;
        RgbImage::from_raw(w, h, buf)
            .ok_or_else(|| RenderError::Gpu(format!("view {i}: image size mismatch")))
    }

    /// Index of the view called `name`.
    pub fn view_index(&self, name: &str) -> Option<usize> {
        self.views.iter().position(|v| v.name == name)
    }
}

/// Wraps a failed GPU wait, mapping or readback as [`RenderError::GpuOp`].
fn gpu_op<E: std::error::Error + Send + Sync + 'static>(
    what: &'static str,
) -> impl FnOnce(E) -> RenderError {
    move |e| RenderError::GpuOp {
        what,
        source: Box::new(e),
    }
}

/// The first adapter of Vulkan, then GL (probing GL first would print EGL platform warnings on a
/// headless machine); `WGPU_BACKEND` picks one explicitly.
fn open_adapter() -> Result<wgpu::Adapter, RenderError> {
    let from_env = std::env::var_os("WGPU_BACKEND").is_some();
    let tries: &[wgpu::Backends] = if from_env {
        &[wgpu::Backends::all()]
    } else {
        &[wgpu::Backends::VULKAN, wgpu::Backends::GL]
    };
    let mut last = None;
    for &backends in tries {
        let mut desc = wgpu::InstanceDescriptor::new_without_display_handle();
        desc.backends = backends;
        let instance = wgpu::Instance::new(desc.with_env());
        match pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions {
            power_preference: wgpu::PowerPreference::HighPerformance,
            force_fallback_adapter: false,
            compatible_surface: None,
            apply_limit_buckets: false,
        })) {
            Ok(a) => return Ok(a),
            Err(source) => {
                last = Some(RenderError::NoAdapter {
                    backends: format!("{backends:?}"),
                    source,
                })
            }
        }
    }
    Err(last.unwrap_or(RenderError::Input("no wgpu backend to try".into())))
}

fn make_instance_buffer(device: &wgpu::Device, cap: usize) -> wgpu::Buffer {
    device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("instances"),
        size: (cap.max(1) * std::mem::size_of::<GpuInstance>()) as u64,
        usage: wgpu::BufferUsages::VERTEX | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    })
}

fn write_layer(
    queue: &wgpu::Queue,
    tex: &wgpu::Texture,
    layer: u32,
    w: u32,
    h: u32,
    bytes_per_texel: u32,
    data: &[u8],
) {
    write_level(queue, tex, layer, 0, w, h, bytes_per_texel, data);
}

/// Writes mip level `level` of array layer `layer`.
#[allow(clippy::too_many_arguments)]
fn write_level(
    queue: &wgpu::Queue,
    tex: &wgpu::Texture,
    layer: u32,
    level: u32,
    w: u32,
    h: u32,
    bytes_per_texel: u32,
    data: &[u8],
) {
    queue.write_texture(
        wgpu::TexelCopyTextureInfo {
            texture: tex,
            mip_level: level,
            origin: wgpu::Origin3d {
                x: 0,
                y: 0,
                z: layer,
            },
            aspect: wgpu::TextureAspect::All,
        },
        data,
        wgpu::TexelCopyBufferLayout {
            offset: 0,
            bytes_per_row: Some(w * bytes_per_texel),
            rows_per_image: Some(h),
        },
        wgpu::Extent3d {
            width: w,
            height: h,
            depth_or_array_layers: 1,
        },
    );
}

/// Checks a description before any GPU work, naming the first bad item.
fn validate(desc: &RendererDesc) -> Result<(), RenderError> {
    if desc.views.is_empty() {
        return Err(RenderError::Input("no views to render".into()));
    }
    for v in &desc.views {
        v.camera.validate().map_err(|e| RenderError::InvalidPart {
            what: format!("view {}", v.name),
            source: Box::new(e),
        })?;
        if !(1..=8).contains(&v.supersample) {
            return Err(RenderError::Input(format!(
                "view {}: supersample {}; must be 1 to 8",
                v.name, v.supersample
            )));
        }
        if !(v.world_scale > 0.1 && v.world_scale <= 4.0) {
            return Err(RenderError::Input(format!(
                "view {}: world_scale {}; must be in (0.1, 4]",
                v.name, v.world_scale
            )));
        }
        if !(v.clip[0] > 0.0 && v.clip[1] > v.clip[0]) {
            return Err(RenderError::Input(format!(
                "view {}: clip {:?}; need 0 < near < far",
                v.name, v.clip
            )));
        }
        if let Some(p) = v.plate {
            if p as usize >= desc.plates.len() {
                return Err(RenderError::Input(format!(
                    "view {}: plate {p} of {}",
                    v.name,
                    desc.plates.len()
                )));
            }
        }
    }
    if let Some(first) = desc.textures.first() {
        if desc
            .textures
            .iter()
            .any(|t| t.dimensions() != first.dimensions())
        {
            return Err(RenderError::Input(
                "material textures must all have the same size".into(),
            ));
        }
    }
    Ok(())
}

/// A uniform binding of the first `size` bytes of `buf` (the dynamic offset selects the view's slot).
fn buffer_binding(buf: &wgpu::Buffer, size: usize) -> wgpu::BindingResource<'_> {
    wgpu::BindingResource::Buffer(wgpu::BufferBinding {
        buffer: buf,
        offset: 0,
        size: wgpu::BufferSize::new(size as u64),
    })
}

/// The views' lens tables and where each view sits in the output and world atlases.
struct AtlasLayout {
    tables: Vec<LensTable>,
    layout: Vec<ViewLayout>,
    out_size: [u32; 2],
    world_size: [u32; 2],
}

/// Builds the lens tables and packs the views into the two atlases, within the adapter's texture size.
fn atlas_layout(views: &[ViewSpec], max_dim: u32) -> Result<AtlasLayout, RenderError> {
    // Lens tables and the atlas layout.
    let tables: Vec<LensTable> = views
        .iter()
        .map(|v| LensTable::new(&v.camera, v.world_scale))
        .collect();
    let out_sizes: Vec<[u32; 2]> = tables.iter().map(|t| [t.width, t.height]).collect();
    let world_sizes: Vec<[u32; 2]> = tables.iter().map(|t| t.world_size).collect();
    let (out_size, out_origins) = shelf_pack(&out_sizes);
    let (world_size, world_origins) = shelf_pack(&world_sizes);
    for (what, s) in [("output", out_size), ("world", world_size)] {
        if s[0] > max_dim || s[1] > max_dim {
            return Err(RenderError::Input(format!(
                "{what} atlas {}×{} px exceeds the adapter's {max_dim} px; render fewer views per renderer",
                s[0], s[1]
            )));
        }
    }
    let layout: Vec<ViewLayout> = tables
        .iter()
        .enumerate()
        .map(|(i, t)| ViewLayout {
            out_origin: out_origins[i],
            world_origin: world_origins[i],
            world_k: t.world_k,
            world_size: t.world_size,
        })
        .collect();
    Ok(AtlasLayout {
        tables,
        layout,
        out_size,
        world_size,
    })
}

/// Every mesh in one vertex and one index buffer, and the instance buffer.
struct Geometry {
    meshes: Vec<MeshRange>,
    vertex_buf: wgpu::Buffer,
    index_buf: wgpu::Buffer,
    instance_buf: wgpu::Buffer,
    instance_cap: usize,
}

/// Uploads the meshes (one degenerate triangle when there are none).
fn upload_geometry(device: &wgpu::Device, desc_meshes: &[Mesh]) -> Geometry {
    let mut vertices: Vec<Vertex> = Vec::new();
    let mut indices: Vec<u32> = Vec::new();
    let mut meshes = Vec::with_capacity(desc_meshes.len());
    for m in desc_meshes {
        meshes.push(MeshRange {
            closed: m.is_closed(),
            radius: m
                .vertices
                .iter()
                .map(|v| v.position.iter().map(|c| c * c).sum::<f32>().sqrt())
                .fold(0.0, f32::max),
            base_vertex: vertices.len() as i32,
            first_index: indices.len() as u32,
            index_count: m.indices.len() as u32,
        });
        vertices.extend_from_slice(&m.vertices);
        indices.extend_from_slice(&m.indices);
    }
    if vertices.is_empty() {
        vertices.push(Vertex {
            position: [0.0; 3],
            normal: [0.0, 0.0, 1.0],
            uv: [0.0; 2],
        });
        indices.extend_from_slice(&[0, 0, 0]);
    }
    let vertex_buf = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
        label: Some("vertices"),
        contents: bytemuck::cast_slice(&vertices),
        usage: wgpu::BufferUsages::VERTEX,
    });
    let index_buf = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
        label: Some("indices"),
        contents: bytemuck::cast_slice(&indices),
        usage: wgpu::BufferUsages::INDEX,
    });
    let instance_cap = 256;
    let instance_buf = make_instance_buffer(device, instance_cap);
    Geometry {
        meshes,
        vertex_buf,
        index_buf,
        instance_buf,
        instance_cap,
    }
}

/// The material textures in one array (a white layer when none are given).
fn material_textures(
    device: &wgpu::Device,
    queue: &wgpu::Queue,
    textures: &[image::RgbaImage],
) -> wgpu::TextureView {
    let (tw, th) = textures.first().map(|t| t.dimensions()).unwrap_or((1, 1));
    let layers = textures.len().max(1) as u32;
    let material_tex = device.create_texture(&wgpu::TextureDescriptor {
        label: Some("materials"),
        size: wgpu::Extent3d {
            width: tw,
            height: th,
            depth_or_array_layers: layers,
        },
        mip_level_count: 1,
        sample_count: 1,
        dimension: wgpu::TextureDimension::D2,
        format: wgpu::TextureFormat::Rgba8Unorm,
        usage: wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::COPY_DST,
        view_formats: &[],
    });
    let white = [255u8; 4];
    for layer in 0..layers {
        let data: &[u8] = textures
            .get(layer as usize)
            .map(|t| t.as_raw().as_slice())
            .unwrap_or(&white);
        write_layer(queue, &material_tex, layer, tw, th, 4, data);
    }
    material_tex.create_view(&wgpu::TextureViewDescriptor {
        dimension: Some(wgpu::TextureViewDimension::D2Array),
        ..Default::default()
    })
}

/// The plate arts in one mip-mapped RG8 array sized to the largest, and that size.
fn plate_textures(
    device: &wgpu::Device,
    queue: &wgpu::Queue,
    plates: &[PlateArt],
) -> (wgpu::TextureView, [u32; 2]) {
    let (pw, ph) = plates
        .iter()
        .fold((1, 1), |(w, h), p| (p.width.max(w), p.height.max(h)));
    let plate_layers = plates.len().max(1) as u32;
    let plate_mips = 32 - pw.max(ph).leading_zeros();
    let plate_tex = device.create_texture(&wgpu::TextureDescriptor {
        label: Some("plates"),
        size: wgpu::Extent3d {
            width: pw,
            height: ph,
            depth_or_array_layers: plate_layers,
        },
        mip_level_count: plate_mips,
        sample_count: 1,
        dimension: wgpu::TextureDimension::D2,
        format: wgpu::TextureFormat::Rg8Unorm,
        usage: wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::COPY_DST,
        view_formats: &[],
    });
    for (layer, p) in plates.iter().enumerate() {
        for (level, (w, h, texels)) in p.mip_chain(pw, ph).iter().enumerate() {
            if level as u32 >= plate_mips {
                break;
            }
            write_level(
                queue,
                &plate_tex,
                layer as u32,
                level as u32,
                *w,
                *h,
                2,
                texels,
            );
        }
    }
    let view = plate_tex.create_view(&wgpu::TextureViewDescriptor {
        dimension: Some(wgpu::TextureViewDimension::D2Array),
        ..Default::default()
    });
    (view, [pw, ph])
}

/// The lens tables in one RGBA32F texture laid out like the output atlas.
fn lens_table_texture(
    device: &wgpu::Device,
    queue: &wgpu::Queue,
    atlas: &AtlasLayout,
) -> wgpu::TextureView {
    let (out_size, tables, layout) = (atlas.out_size, &atlas.tables, &atlas.layout);
    let lut_tex = device.create_texture(&wgpu::TextureDescriptor {
        label: Some("lens tables"),
        size: wgpu::Extent3d {
            width: out_size[0],
            height: out_size[1],
            depth_or_array_layers: 1,
        },
        mip_level_count: 1,
        sample_count: 1,
        dimension: wgpu::TextureDimension::D2,
        format: wgpu::TextureFormat::Rgba32Float,
        usage: wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::COPY_DST,
        view_formats: &[],
    });
    for (t, l) in tables.iter().zip(layout) {
        queue.write_texture(
            texel_at(&lut_tex, l.out_origin),
            bytemuck::cast_slice(&t.rays),
            wgpu::TexelCopyBufferLayout {
                offset: 0,
                bytes_per_row: Some(t.width * 16),
                rows_per_image: Some(t.height),
            },
            wgpu::Extent3d {
                width: t.width,
                height: t.height,
                depth_or_array_layers: 1,
            },
        );
    }
    lut_tex.create_view(&Default::default())
}

/// The world and output atlases, the depth buffer and the readback buffer.
struct Targets {
    world_tex: wgpu::Texture,
    world_view: wgpu::TextureView,
    depth_view: wgpu::TextureView,
    out_tex: wgpu::Texture,
    out_view: wgpu::TextureView,
    readback: wgpu::Buffer,
    padded_row: u32,
}

/// Creates the render targets for atlases of `world_size` and `out_size` px.
fn render_targets(device: &wgpu::Device, world_size: [u32; 2], out_size: [u32; 2]) -> Targets {
    let target = |label, size: [u32; 2], format, usage| {
        device.create_texture(&wgpu::TextureDescriptor {
            label: Some(label),
            size: wgpu::Extent3d {
                width: size[0],
                height: size[1],
                depth_or_array_layers: 1,
            },
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format,
            usage,
            view_formats: &[],
        })
    };
    let world_tex = target(
        "world atlas",
        world_size,
        wgpu::TextureFormat::Rgba8Unorm,
        wgpu::TextureUsages::RENDER_ATTACHMENT
            | wgpu::TextureUsages::TEXTURE_BINDING
            | wgpu::TextureUsages::COPY_SRC,
    );
    let depth_tex = target(
        "world depth",
        world_size,
        wgpu::TextureFormat::Depth32Float,
        wgpu::TextureUsages::RENDER_ATTACHMENT,
    );
    let out_tex = target(
        "output atlas",
        out_size,
        wgpu::TextureFormat::Rgba8Unorm,
        wgpu::TextureUsages::RENDER_ATTACHMENT
            | wgpu::TextureUsages::COPY_SRC
            | wgpu::TextureUsages::COPY_DST,
    );
    let world_view = world_tex.create_view(&Default::default());
    let depth_view = depth_tex.create_view(&Default::default());
    let out_view = out_tex.create_view(&Default::default());
    let padded_row = (out_size[0] * 4).div_ceil(256) * 256;
    let readback = device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("readback"),
        size: u64::from(padded_row) * u64::from(out_size[1]),
        usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
        mapped_at_creation: false,
    });
    Targets {
        world_tex,
        world_view,
        depth_view,
        out_tex,
        out_view,
        readback,
        padded_row,
    }
}

/// The per-view uniform buffers and the bind groups of the two passes (with their layouts).
struct Bindings {
    world_uniforms: wgpu::Buffer,
    compose_uniforms: wgpu::Buffer,
    world_bind_layout: wgpu::BindGroupLayout,
    compose_bind_layout: wgpu::BindGroupLayout,
    world_bind: wgpu::BindGroup,
    compose_bind: wgpu::BindGroup,
}

/// The textures each pass samples.
struct PassInputs<'a> {
    material_view: &'a wgpu::TextureView,
    plate_view: &'a wgpu::TextureView,
    world_view: &'a wgpu::TextureView,
    lut_view: &'a wgpu::TextureView,
}

/// Uniforms (one 256-byte slot per view), samplers and the bind groups of the world and compose passes.
fn bindings(device: &wgpu::Device, views: usize, inputs: &PassInputs<'_>) -> Bindings {
    let PassInputs {
        material_view,
        plate_view,
        world_view,
        lut_view,
    } = inputs;
    let nviews = views.max(1) as u64;
    let uniform = |label| {
        device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(label),
            size: UNIFORM_STRIDE * nviews,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        })
    };
    let world_uniforms = uniform("world uniforms");
    let compose_uniforms = uniform("compose uniforms");
    let linear = device.create_sampler(&wgpu::SamplerDescriptor {
        label: Some("linear"),
        address_mode_u: wgpu::AddressMode::Repeat,
        address_mode_v: wgpu::AddressMode::Repeat,
        mag_filter: wgpu::FilterMode::Linear,
        min_filter: wgpu::FilterMode::Linear,
        ..Default::default()
    });
    let clamp = device.create_sampler(&wgpu::SamplerDescriptor {
        label: Some("linear clamp"),
        mag_filter: wgpu::FilterMode::Linear,
        min_filter: wgpu::FilterMode::Linear,
        mipmap_filter: wgpu::MipmapFilterMode::Linear,
        ..Default::default()
    });

    let uniform_entry = |size: u64| wgpu::BindGroupLayoutEntry {
        binding: 0,
        visibility: wgpu::ShaderStages::VERTEX | wgpu::ShaderStages::FRAGMENT,
        ty: wgpu::BindingType::Buffer {
            ty: wgpu::BufferBindingType::Uniform,
            has_dynamic_offset: true,
            min_binding_size: wgpu::BufferSize::new(size),
        },
        count: None,
    };
    let tex_entry = |binding, dim, filterable| wgpu::BindGroupLayoutEntry {
        binding,
        visibility: wgpu::ShaderStages::FRAGMENT,
        ty: wgpu::BindingType::Texture {
            sample_type: wgpu::TextureSampleType::Float { filterable },
            view_dimension: dim,
            multisampled: false,
        },
        count: None,
    };
    let sampler_entry = |binding| wgpu::BindGroupLayoutEntry {
        binding,
        visibility: wgpu::ShaderStages::FRAGMENT,
        ty: wgpu::BindingType::Sampler(wgpu::SamplerBindingType::Filtering),
        count: None,
    };
    let world_bind_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
        label: Some("world"),
        entries: &[
            uniform_entry(std::mem::size_of::<WorldUniform>() as u64),
            tex_entry(1, wgpu::TextureViewDimension::D2Array, true),
            sampler_entry(2),
            tex_entry(3, wgpu::TextureViewDimension::D2Array, true),
            sampler_entry(4),
        ],
    });
    let compose_bind_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
        label: Some("compose"),
        entries: &[
            uniform_entry(std::mem::size_of::<ComposeUniform>() as u64),
            tex_entry(1, wgpu::TextureViewDimension::D2, true),
            tex_entry(2, wgpu::TextureViewDimension::D2, false),
            tex_entry(3, wgpu::TextureViewDimension::D2Array, true),
            sampler_entry(4),
        ],
    });
    let world_bind = device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some("world"),
        layout: &world_bind_layout,
        entries: &[
            wgpu::BindGroupEntry {
                binding: 0,
                resource: buffer_binding(&world_uniforms, std::mem::size_of::<WorldUniform>()),
            },
            wgpu::BindGroupEntry {
                binding: 1,
                resource: wgpu::BindingResource::TextureView(material_view),
            },
            wgpu::BindGroupEntry {
                binding: 2,
                resource: wgpu::BindingResource::Sampler(&linear),
            },
            wgpu::BindGroupEntry {
                binding: 3,
                resource: wgpu::BindingResource::TextureView(plate_view),
            },
            wgpu::BindGroupEntry {
                binding: 4,
                resource: wgpu::BindingResource::Sampler(&clamp),
            },
        ],
    });
    let compose_bind = device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some("compose"),
        layout: &compose_bind_layout,
        entries: &[
            wgpu::BindGroupEntry {
                binding: 0,
                resource: buffer_binding(&compose_uniforms, std::mem::size_of::<ComposeUniform>()),
            },
            wgpu::BindGroupEntry {
                binding: 1,
                resource: wgpu::BindingResource::TextureView(world_view),
            },
            wgpu::BindGroupEntry {
                binding: 2,
                resource: wgpu::BindingResource::TextureView(lut_view),
            },
            wgpu::BindGroupEntry {
                binding: 3,
                resource: wgpu::BindingResource::TextureView(plate_view),
            },
            wgpu::BindGroupEntry {
                binding: 4,
                resource: wgpu::BindingResource::Sampler(&clamp),
            },
        ],
    });
    Bindings {
        world_uniforms,
        compose_uniforms,
        world_bind_layout,
        compose_bind_layout,
        world_bind,
        compose_bind,
    }
}

/// The render pipelines: world (culled, opaque, blended, plate quad) and compose (with and without plate).
struct Pipelines {
    culled: wgpu::RenderPipeline,
    opaque: wgpu::RenderPipeline,
    blend: wgpu::RenderPipeline,
    plate: wgpu::RenderPipeline,
    compose: wgpu::RenderPipeline,
    compose_plain: wgpu::RenderPipeline,
}

/// Compiles the shaders and builds every pipeline over the passes' bind group layouts.
fn pipelines(device: &wgpu::Device, b: &Bindings) -> Pipelines {
    let (world_bind_layout, compose_bind_layout) = (&b.world_bind_layout, &b.compose_bind_layout);
    let world_shader = device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some("world.wgsl"),
        source: wgpu::ShaderSource::Wgsl(include_str!("shaders/world.wgsl").into()),
    });
    let compose_shader = device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some("compose.wgsl"),
        source: wgpu::ShaderSource::Wgsl(include_str!("shaders/compose.wgsl").into()),
    });
    let world_pl = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
        label: Some("world"),
        bind_group_layouts: &[Some(world_bind_layout)],
        immediate_size: 0,
    });
    let compose_pl = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
        label: Some("compose"),
        bind_group_layouts: &[Some(compose_bind_layout)],
        immediate_size: 0,
    });
    let vertex_attrs = wgpu::vertex_attr_array![0 => Float32x3, 1 => Float32x3, 2 => Float32x2];
    let instance_attrs = wgpu::vertex_attr_array![
        3 => Float32x4, 4 => Float32x4, 5 => Float32x4,
        6 => Float32x3, 7 => Float32x3, 8 => Float32x3,
        9 => Float32x4, 10 => Uint32x4
    ];
    let buffers = [
        Some(wgpu::VertexBufferLayout {
            array_stride: std::mem::size_of::<Vertex>() as u64,
            step_mode: wgpu::VertexStepMode::Vertex,
            attributes: &vertex_attrs,
        }),
        Some(wgpu::VertexBufferLayout {
            array_stride: std::mem::size_of::<GpuInstance>() as u64,
            step_mode: wgpu::VertexStepMode::Instance,
            attributes: &instance_attrs,
        }),
    ];
    let world_pipeline = |label, blend: Option<wgpu::BlendState>, depth_write, cull_mode| {
        device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
            label: Some(label),
            layout: Some(&world_pl),
            vertex: wgpu::VertexState {
                module: &world_shader,
                entry_point: Some("vs_main"),
                compilation_options: Default::default(),
                buffers: &buffers,
            },
            primitive: wgpu::PrimitiveState {
                topology: wgpu::PrimitiveTopology::TriangleList,
                cull_mode,
                ..Default::default()
            },
            depth_stencil: Some(wgpu::DepthStencilState {
                format: wgpu::TextureFormat::Depth32Float,
                depth_write_enabled: Some(depth_write),
                depth_compare: Some(wgpu::CompareFunction::Less),
                stencil: Default::default(),
                bias: Default::default(),
            }),
            multisample: Default::default(),
            fragment: Some(wgpu::FragmentState {
                module: &world_shader,
                entry_point: Some("fs_main"),
                compilation_options: Default::default(),
                targets: &[Some(wgpu::ColorTargetState {
                    format: wgpu::TextureFormat::Rgba8Unorm,
                    blend,
                    write_mask: wgpu::ColorWrites::ALL,
                })],
            }),
            multiview_mask: None,
            cache: None,
        })
    };
    // Meshes are counter-clockwise seen from outside, which the projection keeps on screen.
    let culled_pipeline = world_pipeline("world culled", None, true, Some(wgpu::Face::Back));
    let opaque_pipeline = world_pipeline("world opaque", None, true, None);
    let blend_pipeline = world_pipeline(
        "world blended",
        Some(wgpu::BlendState::ALPHA_BLENDING),
        false,
        None,
    );
    // The print as a textured quad in the world pass (views with one sample per pixel).
    let plate_pipeline = device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
        label: Some("world plate"),
        layout: Some(&world_pl),
        vertex: wgpu::VertexState {
            module: &world_shader,
            entry_point: Some("vs_plate"),
            compilation_options: Default::default(),
            buffers: &[],
        },
        primitive: wgpu::PrimitiveState {
            topology: wgpu::PrimitiveTopology::TriangleStrip,
            cull_mode: None,
            ..Default::default()
        },
        depth_stencil: Some(wgpu::DepthStencilState {
            format: wgpu::TextureFormat::Depth32Float,
            depth_write_enabled: Some(false),
            depth_compare: Some(wgpu::CompareFunction::Always),
            stencil: Default::default(),
            bias: Default::default(),
        }),
        multisample: Default::default(),
        fragment: Some(wgpu::FragmentState {
            module: &world_shader,
            entry_point: Some("fs_plate"),
            compilation_options: Default::default(),
            targets: &[Some(wgpu::ColorTargetState {
                format: wgpu::TextureFormat::Rgba8Unorm,
                blend: Some(wgpu::BlendState::PREMULTIPLIED_ALPHA_BLENDING),
                write_mask: wgpu::ColorWrites::COLOR,
            })],
        }),
        multiview_mask: None,
        cache: None,
    });
    let compose_for = |label, entry| {
        device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
            label: Some(label),
            layout: Some(&compose_pl),
            vertex: wgpu::VertexState {
                module: &compose_shader,
                entry_point: Some("vs_main"),
                compilation_options: Default::default(),
                buffers: &[],
            },
            primitive: Default::default(),
            depth_stencil: None,
            multisample: Default::default(),
            fragment: Some(wgpu::FragmentState {
                module: &compose_shader,
                entry_point: Some(entry),
                compilation_options: Default::default(),
                targets: &[Some(wgpu::ColorTargetState {
                    format: wgpu::TextureFormat::Rgba8Unorm,
                    blend: None,
                    write_mask: wgpu::ColorWrites::ALL,
                })],
            }),
            multiview_mask: None,
            cache: None,
        })
    };
    // Views without sub-rays through a plate skip the plate code entirely (llvmpipe runs both
    // sides of a branch, so one shader for both would make every pixel pay for the plate).
    let compose_plain_pipeline = compose_for("compose plain", "fs_plain");
    let compose_pipeline = compose_for("compose", "fs_main");
    Pipelines {
        culled: culled_pipeline,
        opaque: opaque_pipeline,
        blend: blend_pipeline,
        plate: plate_pipeline,
        compose: compose_pipeline,
        compose_plain: compose_plain_pipeline,
    }
}
