//! A pinhole camera: the view-projection the pass draws with and the primary rays
//! the CPU reference traces, from the same numbers.
//!
//! Right-handed, Y up, looking down −Z in view space (glTF cameras). The
//! projection maps depth to [0, 1] (wgpu's clip space); pixel (x, y) with y down
//! covers NDC x ∈ [−1, 1] left to right and y ∈ [1, −1] top to bottom.

use crate::scene::{CameraData, SceneData};
use glam::{Mat4, Vec3};

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Camera {
    pub position: Vec3,
    /// Unit view direction.
    pub forward: Vec3,
    /// Unit up vector, orthogonal to `forward`.
    pub up: Vec3,
    /// Vertical field of view, radians.
    pub fov_y: f32,
    pub near: f32,
    pub far: f32,
}

impl Camera {
    /// Looking from `position` at `target`, world +Y up (+Z when looking along Y).
    pub fn look_at(position: Vec3, target: Vec3, fov_y: f32, near: f32, far: f32) -> Camera {
        let forward = (target - position).normalize_or(Vec3::NEG_Z);
        let world_up = if forward.y.abs() > 0.999 { Vec3::Z } else { Vec3::Y };
        let right = forward.cross(world_up).normalize();
        Camera {
            position,
            forward,
            up: right.cross(forward),
            fov_y,
            near,
            far,
        }
    }

    /// A glTF camera node (looks down its local −Z, +Y up).
    pub fn from_gltf(c: &CameraData, scene_radius: f32) -> Camera {
        let position = c.world.transform_point3(Vec3::ZERO);
        let forward = c.world.transform_vector3(Vec3::NEG_Z).normalize_or(Vec3::NEG_Z);
        let up0 = c.world.transform_vector3(Vec3::Y);
        let right = forward.cross(up0).normalize_or(Vec3::X);
        Camera {
            position,
            forward,
            up: right.cross(forward),
            fov_y: c.yfov,
            near: c.znear.max(1e-4),
            far: c.zfar.unwrap_or(c.znear.max(1e-4) + 100.0 * scene_radius.max(1.0)),
        }
    }

    /// The scene's first glTF camera, else one framing its bounds from the front
    /// (+Z) and a little above, far enough for the bounding sphere to fill the view.
    pub fn default_for(scene: &SceneData, aspect: f32) -> Camera {
        let (lo, hi) = scene.bounds().unwrap_or((Vec3::splat(-1.0), Vec3::ONE));
        let (centre, radius) = ((lo + hi) * 0.5, ((hi - lo).length() * 0.5).max(1e-6));
        if let Some(c) = scene.cameras.first() {
            return Camera::from_gltf(c, radius);
        }
        let fov_y = 45f32.to_radians();
        // The sphere fits when its angular radius is within the smaller half-angle.
        let half = (fov_y * 0.5).min((aspect * (fov_y * 0.5).tan()).atan());
        let distance = radius / half.sin();
        let dir = Vec3::new(0.0, 0.25, 1.0).normalize();
        Camera::look_at(
            centre + dir * distance,
            centre,
            fov_y,
            (distance - radius).max(distance * 1e-3),
            distance + 2.0 * radius,
        )
    }

    /// The camera a viewer asks for: `default_for` the scene, moved to `position`
    /// and/or aimed at `look_at` (default: the scene's centre) with near and far
    /// planes that enclose the scene's bounds from there, and/or given `fov_y`
    /// (radians). With none of them, the default camera.
    pub fn framing(
        scene: &SceneData,
        aspect: f32,
        position: Option<Vec3>,
        look_at: Option<Vec3>,
        fov_y: Option<f32>,
    ) -> Camera {
        let mut camera = Camera::default_for(scene, aspect);
        if position.is_none() && look_at.is_none() {
            if let Some(f) = fov_y {
                camera.fov_y = f;
            }
            return camera;
        }
        let (lo, hi) = scene.bounds().unwrap_or((Vec3::splat(-1.0), Vec3::ONE));
        let pos = position.unwrap_or(camera.position);
        let at = look_at.unwrap_or((lo + hi) * 0.5);
        let far = (0..8)
            .map(|k| {
                let c = Vec3::new(
                    if k & 1 == 0 { lo.x } else { hi.x },
                    if k & 2 == 0 { lo.y } else { hi.y },
                    if k & 4 == 0 { lo.z } else { hi.z },
                );
                c.distance(pos)
            })
            .fold(0.0f32, f32::max);
        Camera::look_at(
            pos,
            at,
            fov_y.unwrap_or(camera.fov_y),
            (far * 1e-4).max(1e-4),
            far * 1.5 + 1e-3,
        )
    }

    pub fn view(&self) -> Mat4 {
        glam::camera::rh::view::look_to_mat4(self.position, self.forward, self.up)
    }

    /// Perspective projection with depth in [0, 1].
    pub fn projection(&self, aspect: f32) -> Mat4 {
        // wgpu's clip space is DirectX's: depth in [0, 1], y up.
        glam::camera::rh::proj::directx::perspective(self.fov_y, aspect, self.near, self.far)
    }

    pub fn view_proj(&self, aspect: f32) -> Mat4 {
        self.projection(aspect) * self.view()
    }

    /// Direction of the primary ray through pixel-space point (px, py) of a
    /// `width`×`height` image (pixel centres at half-integers).
    pub fn ray(&self, px: f32, py: f32, width: u32, height: u32) -> Vec3 {
        let aspect = width as f32 / height as f32;
        let t = (self.fov_y * 0.5).tan();
        let x = (2.0 * px / width as f32 - 1.0) * t * aspect;
        let y = (1.0 - 2.0 * py / height as f32) * t;
        let right = self.forward.cross(self.up);
        (self.forward + right * x + self.up * y).normalize()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rays_and_projection_agree() {
        let c = Camera::look_at(Vec3::new(1.0, 2.0, 3.0), Vec3::new(0.0, 0.5, -1.0), 0.9, 0.1, 50.0);
        let (w, h) = (320, 200);
        let vp = c.view_proj(w as f32 / h as f32);
        for (px, py) in [(0.5, 0.5), (160.0, 100.0), (300.25, 17.5)] {
            let p = c.position + c.ray(px, py, w, h) * 4.0;
            let ndc = vp.project_point3(p);
            let (sx, sy) = ((ndc.x + 1.0) * 0.5 * w as f32, (1.0 - ndc.y) * 0.5 * h as f32);
            assert!(
                (sx - px).abs() < 1e-3 && (sy - py).abs() < 1e-3,
                "{px},{py} -> {sx},{sy}"
            );
            assert!(ndc.z > 0.0 && ndc.z < 1.0);
        }
    }
}
