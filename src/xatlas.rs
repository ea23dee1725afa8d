//! Declarations for the xatlas C++ library that the `xatlas-rs` crate compiles.
//!
//! The crate's own bindings carry MSVC symbol names and fail to link on Linux; the library itself
//! is fine, so these declarations name the same functions by their Itanium (g++/clang) link names.
//! The struct layouts follow `vendor/xatlas.h` of xatlas-rs 0.1.3 field for field.
#![allow(non_snake_case, dead_code)]

use std::os::raw::c_void;

// Pull in the crate so its static library and libstdc++ are linked.
use xatlas_rs as _;

#[repr(C)]
pub struct Chart {
    pub atlasIndex: u32,
    pub indexArray: *mut u32,
    pub indexCount: u32,
}

#[repr(C)]
#[derive(Clone, Copy)]
pub struct Vertex {
    pub atlasIndex: i32,
    pub uv: [f32; 2],
    pub xref: u32,
}

#[repr(C)]
pub struct Mesh {
    pub chartArray: *mut Chart,
    pub chartCount: u32,
    pub indexArray: *mut u32,
    pub indexCount: u32,
    pub vertexArray: *mut Vertex,
    pub vertexCount: u32,
}

#[repr(C)]
pub struct Atlas {
    pub width: u32,
    pub height: u32,
    pub atlasCount: u32,
    pub chartCount: u32,
    pub meshCount: u32,
    pub meshes: *mut Mesh,
    pub utilization: *mut f32,
    pub texelsPerUnit: f32,
}

pub const INDEX_FORMAT_UINT32: i32 = 1;

#[repr(C)]
pub struct MeshDecl {
    pub vertexCount: u32,
    pub vertexPositionData: *const c_void,
    pub vertexPositionStride: u32,
    pub vertexNormalData: *const c_void,
    pub vertexNormalStride: u32,
    pub vertexUvData: *const c_void,
    pub vertexUvStride: u32,
    pub indexCount: u32,
    pub indexData: *const c_void,
    pub indexOffset: i32,
    pub indexFormat: i32,
    pub faceIgnoreData: *const bool,
}

#[repr(C)]
#[derive(Clone, Copy)]
pub struct ChartOptions {
    pub maxChartArea: f32,
    pub maxBoundaryLength: f32,
    pub proxyFitMetricWeight: f32,
    pub roundnessMetricWeight: f32,
    pub straightnessMetricWeight: f32,
    pub normalSeamMetricWeight: f32,
    pub textureSeamMetricWeight: f32,
    pub maxThreshold: f32,
    pub growFaceCount: u32,
    pub maxIterations: u32,
}

impl Default for ChartOptions {
    /// The defaults of xatlas.h.
    fn default() -> Self {
        ChartOptions {
            maxChartArea: 0.0,
            maxBoundaryLength: 0.0,
            proxyFitMetricWeight: 2.0,
            roundnessMetricWeight: 0.01,
            straightnessMetricWeight: 6.0,
            normalSeamMetricWeight: 4.0,
            textureSeamMetricWeight: 0.5,
            maxThreshold: 2.0,
            growFaceCount: 32,
            maxIterations: 1,
        }
    }
}

#[repr(C)]
#[derive(Clone, Copy)]
pub struct PackOptions {
    pub attempts: i32,
    pub texelsPerUnit: f32,
    pub resolution: u32,
    pub maxChartSize: u32,
    pub blockAlign: bool,
    pub conservative: bool,
    pub padding: u32,
}

impl Default for PackOptions {
    /// The defaults of xatlas.h.
    fn default() -> Self {
        PackOptions {
            attempts: 4096,
            texelsPerUnit: 0.0,
            resolution: 0,
            maxChartSize: 1024,
            blockAlign: false,
            conservative: false,
            padding: 0,
        }
    }
}

pub type ProgressFunc = Option<unsafe extern "C" fn(i32, i32, *mut c_void)>;
pub type ParameterizeFunc = Option<unsafe extern "C" fn(*const f32, *mut f32, u32, *const u32, u32, bool)>;

unsafe extern "C" {
    #[link_name = "_ZN6xatlas6CreateEv"]
    pub fn Create() -> *mut Atlas;
    #[link_name = "_ZN6xatlas7DestroyEPNS_5AtlasE"]
    pub fn Destroy(atlas: *mut Atlas);
    #[link_name = "_ZN6xatlas7AddMeshEPNS_5AtlasERKNS_8MeshDeclE"]
    pub fn AddMesh(atlas: *mut Atlas, decl: *const MeshDecl) -> i32;
    #[link_name = "_ZN6xatlas13ComputeChartsEPNS_5AtlasENS_12ChartOptionsEPFvNS_16ProgressCategory4EnumEiPvES5_"]
    pub fn ComputeCharts(atlas: *mut Atlas, options: ChartOptions, progress: ProgressFunc, user: *mut c_void);
    #[link_name = "_ZN6xatlas18ParameterizeChartsEPNS_5AtlasEPFvPKfPfjPKjjbEPFvNS_16ProgressCategory4EnumEiPvESB_"]
    pub fn ParameterizeCharts(atlas: *mut Atlas, func: ParameterizeFunc, progress: ProgressFunc, user: *mut c_void);
    #[link_name = "_ZN6xatlas8SetPrintEPFiPKczEb"]
    pub fn SetPrint(print: Option<unsafe extern "C" fn()>, verbose: bool);
    #[link_name = "_ZN6xatlas10PackChartsEPNS_5AtlasENS_11PackOptionsEPFvNS_16ProgressCategory4EnumEiPvES5_"]
    pub fn PackCharts(atlas: *mut Atlas, options: PackOptions, progress: ProgressFunc, user: *mut c_void);
}

/// Owns an `xatlas::Atlas` and destroys it on drop.
pub struct AtlasHandle(pub *mut Atlas);

impl AtlasHandle {
    /// A new, empty atlas.
    pub fn new() -> Self {
        // SAFETY: Create has no preconditions and returns a heap atlas owned by this handle.
        AtlasHandle(unsafe { Create() })
    }

    /// The atlas struct (valid until drop).
    pub fn get(&self) -> &Atlas {
        // SAFETY: the pointer came from Create and lives until Drop.
        unsafe { &*self.0 }
    }

    /// The output meshes, copied out as (vertices, indices), one per AddMesh call.
    pub fn meshes(&self) -> Vec<(Vec<Vertex>, Vec<u32>)> {
        let a = self.get();
        let mut out = Vec::with_capacity(a.meshCount as usize);
        for m in 0..a.meshCount as usize {
            // SAFETY: xatlas fills meshCount meshes with vertexCount vertices and indexCount indices.
            unsafe {
                let mesh = &*a.meshes.add(m);
                let v = std::slice::from_raw_parts(mesh.vertexArray, mesh.vertexCount as usize).to_vec();
                let i = std::slice::from_raw_parts(mesh.indexArray, mesh.indexCount as usize).to_vec();
                out.push((v, i));
            }
        }
        out
    }
}

impl Drop for AtlasHandle {
    fn drop(&mut self) {
        // SAFETY: created by Create, destroyed once.
        unsafe { Destroy(self.0) }
    }
}
