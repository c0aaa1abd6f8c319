//! Where an instance's texels live in an atlas: the one type the layout stages
//! (authored and generated light-map layouts, the normal bake's single chart
//! page) hand to the rasterizer.

/// Where one instance's texels live.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Placement {
    pub instance: u32,
    pub atlas: u32,
    /// (sx, sy, ox, oy): atlas uv = uv × (sx, sy) + (ox, oy).
    pub scale_offset: [f32; 4],
}

/// The `scale_offset` that keeps uvs as they are.
pub const IDENTITY: [f32; 4] = [1.0, 1.0, 0.0, 0.0];

impl Placement {
    /// Every instance of a scene at the identity in atlas 0 (the normal bake's layout:
    /// TEXCOORD_0 as authored).
    pub fn identity_for(instances: usize) -> Vec<Placement> {
        (0..instances as u32)
            .map(|instance| Placement {
                instance,
                atlas: 0,
                scale_offset: IDENTITY,
            })
            .collect()
    }
}
