// Kiln light maps in three.js: `applyKilnLightmaps(gltf, baseUrl, options)`.
//
// A bake written by `kiln bake lightmap` is a glTF whose lightmapped nodes carry
// `extras.kiln_lightmap = { atlas, scale_offset: [sx, sy, ox, oy], uri }` (GLTFLoader
// puts node extras in `object.userData`) and whose root lists the atlases in
// `extras.kiln_lightmaps.atlases[i]` (with their compact copies in `encoded`).
// docs/CONVENTIONS.md is the contract; docs/ENGINES.md explains the mapping.
//
// For each lightmapped mesh this sets `material.lightMap` to its atlas on UV
// channel 1 (TEXCOORD_1) with `repeat = (sx, sy)`, `offset = (ox, oy)`, and
// `lightMapIntensity = π`: an atlas texel holds E/π (irradiance over π), three.js
// adds `lightMap × lightMapIntensity` to the irradiance and its diffuse BRDF
// divides by π, so the shaded colour is base × E/π, as in Kiln's runtime.
// Materials are cloned per node (a lightMap belongs to a material, and nodes
// sharing a mesh have different scale_offset); atlas textures are shared.
//
// options.encoding: 'exr' (default, the source of truth), 'rgbm' or 'ktx2'
// (written with `--encoding`); options.renderer is needed for 'rgbm' (decoded
// on the GPU) and 'ktx2' (KTX2Loader.detectSupport). options.lambert: replace
// each MeshStandardMaterial by a MeshLambertMaterial with the same colour, maps
// and emission (three's standard material splits irradiance with a Fresnel
// term, which Kiln's Lambertian bake and runtime do not).
//
// Directional bakes (`--directional mono-sh|sh`: `atlases[i].directional`):
// the L1 image is loaded too and each material's light-map term is evaluated
// at the mapped normal (docs/CONVENTIONS.md, "Directional light maps"; the
// GLSL below is Kiln's WGSL `directional_irradiance` line for line), patched
// into three's `lights_fragment_maps` chunk. options.directional = false reads
// the light map alone.

import * as THREE from 'three';
import { EXRLoader } from 'three/addons/loaders/EXRLoader.js';
import { KTX2Loader } from 'three/addons/loaders/KTX2Loader.js';

export async function applyKilnLightmaps(gltf, baseUrl, options = {}) {
	const encoding = options.encoding ?? 'exr';
	const root = gltf.parser.json.extras?.kiln_lightmaps;
	if (!root) return 0;
	const atlases = await Promise.all(root.atlases.map((a) => loadAtlas(a, baseUrl, encoding, options)));
	const dirs = await Promise.all(
		root.atlases.map((a) => (a.directional && options.directional !== false ? loadDirectional(a, baseUrl) : null)),
	);
	let lit = 0;
	gltf.scene.traverse((object) => {
		const lm = object.userData?.kiln_lightmap;
		if (!lm) return;
		// A node's mesh may be a Mesh, or a Group of one Mesh per primitive.
		const meshes = [];
		object.traverse((o) => {
			if (o.isMesh && (o === object || o.parent === object)) meshes.push(o);
		});
		for (const mesh of meshes) {
			const { texture, topFirst } = atlases[lm.atlas];
			const tex = texture.clone(); // shares the image, own transform
			const [sx, sy, ox, oy] = lm.scale_offset;
			tex.channel = 1;
			// Atlas uv = TEXCOORD_1 × (sx, sy) + (ox, oy), v down from the top row.
			// A texture whose rows were uploaded bottom first (EXRLoader's) has
			// t = 1 − v there.
			tex.repeat.set(sx, topFirst ? sy : -sy);
			tex.offset.set(ox, topFirst ? oy : 1 - oy);
			tex.needsUpdate = true;
			const clone = (m) => {
				const c = options.lambert && m.isMeshStandardMaterial ? toLambert(m) : m.clone();
				c.lightMap = tex;
				c.lightMapIntensity = Math.PI;
				if (dirs[lm.atlas]) directional(c, dirs[lm.atlas], topFirst, root.atlases[lm.atlas].height);
				return c;
			};
			mesh.material = Array.isArray(mesh.material) ? mesh.material.map(clone) : clone(mesh.material);
			lit++;
		}
	});
	return lit;
}

// The GLSL of Kiln's directional reading (scene.wgsl): E(n')/π of one channel
// from L0 and L1, n the surface normal and np the mapped one, world space.
const KILN_DIRECTIONAL = /* glsl */ `
uniform sampler2D kilnDir;
uniform float kilnDirLayers;
uniform float kilnAtlasRows;
uniform float kilnTopFirst;
float kilnDirectional(float l0, vec3 l1, vec3 n, vec3 np) {
	if (l0 <= 0.0) return max(l0, 0.0);
	float a = dot(l1, n);
	float b = length(l1 - n * a);
	float A = a - 2.0 / 3.0 * l0;
	float w = clamp(0.3 * (4.0 * A + sqrt(36.0 * A * A + 20.0 * b * b)), 0.0, l0);
	vec3 d = l1 - n * (2.0 / 3.0 * (l0 - w));
	float dn = dot(d, n);
	float gain = dn > 0.0 ? min(max(dot(d, np), 0.0) / dn, 8.0) : 0.0;
	return max((l0 - w) * 0.5 * (1.0 + dot(n, np)), 0.0) + w * gain;
}
// Layer k of the L1 image at the light map's uv: v (down from the top row)
// clamped to the layer's texel centres; the image's rows are bottom first.
vec3 kilnLayer(vec2 uv, float k) {
	float v = kilnTopFirst > 0.5 ? uv.y : 1.0 - uv.y;
	v = clamp(v, 0.5 / kilnAtlasRows, 1.0 - 0.5 / kilnAtlasRows);
	return texture2D(kilnDir, vec2(uv.x, 1.0 - (v + k) / kilnDirLayers)).rgb;
}
vec3 kilnLightmap(vec3 l0, vec2 uv, vec3 n, vec3 np) {
	vec3 lr, lg, lb;
	if (kilnDirLayers > 2.0) {
		vec3 x = kilnLayer(uv, 0.0), y = kilnLayer(uv, 1.0), z = kilnLayer(uv, 2.0);
		lr = vec3(x.r, y.r, z.r); lg = vec3(x.g, y.g, z.g); lb = vec3(x.b, y.b, z.b);
	} else {
		float lum = dot(l0, vec3(0.2126, 0.7152, 0.0722));
		vec3 k = lum > 0.0 ? kilnLayer(uv, 0.0) / lum : vec3(0.0);
		lr = k * l0.r; lg = k * l0.g; lb = k * l0.b;
	}
	return vec3(kilnDirectional(l0.r, lr, n, np), kilnDirectional(l0.g, lg, n, np), kilnDirectional(l0.b, lb, n, np));
}
`;

// Make material `m` read its light map as a directional one: `dir` the L1
// image and its layer count, `topFirst` how the light map's rows lie.
function directional(m, dir, topFirst, rows) {
	const plain = 'vec3 lightMapIrradiance = lightMapTexel.rgb * lightMapIntensity;';
	const chunk = THREE.ShaderChunk.lights_fragment_maps;
	if (!chunk.includes(plain)) throw new Error('three.js changed its light-map chunk: update kiln-lightmaps.js');
	const kiln = chunk.replace(
		plain,
		'vec3 lightMapIrradiance = kilnLightmap(lightMapTexel.rgb, vLightMapUv,' +
			' normalize(inverseTransformDirection(nonPerturbedNormal, viewMatrix)),' +
			' normalize(inverseTransformDirection(normal, viewMatrix))) * lightMapIntensity;',
	);
	m.onBeforeCompile = (shader) => {
		shader.uniforms.kilnDir = { value: dir.texture };
		shader.uniforms.kilnDirLayers = { value: dir.layers };
		shader.uniforms.kilnAtlasRows = { value: rows };
		shader.uniforms.kilnTopFirst = { value: topFirst ? 1 : 0 };
		shader.fragmentShader = shader.fragmentShader
			.replace('void main() {', KILN_DIRECTIONAL + 'void main() {')
			.replace('#include <lights_fragment_maps>', kiln);
	};
	m.customProgramCacheKey = () => `kiln-directional-${dir.layers}`;
}

// Linear data, bilinear, clamped, no MIP chain: how Kiln's runtime samples light maps.
function sampledAsLightmap(tex) {
	tex.colorSpace = THREE.LinearSRGBColorSpace;
	tex.flipY = false;
	tex.generateMipmaps = false;
	tex.minFilter = THREE.LinearFilter;
	tex.magFilter = THREE.LinearFilter;
	tex.wrapS = tex.wrapT = THREE.ClampToEdgeWrapping;
	tex.needsUpdate = true;
	return tex;
}

// A directional atlas's L1 image (always the EXR, rows bottom first).
async function loadDirectional(atlas, baseUrl) {
	const tex = await new EXRLoader().setDataType(THREE.HalfFloatType).loadAsync(baseUrl + atlas.directional.uri);
	return { texture: sampledAsLightmap(tex), layers: atlas.directional.layers };
}

function toLambert(m) {
	return new THREE.MeshLambertMaterial({
		name: m.name,
		color: m.color,
		map: m.map,
		emissive: m.emissive,
		emissiveMap: m.emissiveMap,
		emissiveIntensity: m.emissiveIntensity,
		normalMap: m.normalMap,
		normalScale: m.normalScale,
		side: m.side,
		transparent: m.transparent,
		opacity: m.opacity,
		alphaTest: m.alphaTest,
		vertexColors: m.vertexColors,
	});
}

// An atlas texture, linear, bilinear, clamped, no MIP chain (as Kiln's runtime
// samples it), and whether its first row is the atlas's top row (glTF's UV
// origin): the KTX2 and RGBM paths keep the file's rows; EXRLoader stores them
// bottom first.
async function loadAtlas(atlas, baseUrl, encoding, options) {
	let tex;
	let topFirst = true;
	if (encoding === 'exr') {
		tex = await new EXRLoader().setDataType(THREE.HalfFloatType).loadAsync(baseUrl + atlas.uri);
		topFirst = false;
	} else {
		const copy = (atlas.encoded ?? []).find((e) => e.encoding === encoding);
		if (!copy) throw new Error(`atlas ${atlas.uri} has no ${encoding} copy: bake with --encoding ${encoding}`);
		if (encoding === 'ktx2') {
			const loader = new KTX2Loader().detectSupport(options.renderer);
			tex = await loader.loadAsync(baseUrl + copy.uri);
			loader.dispose();
		} else if (encoding === 'rgbm') {
			tex = await decodeRgbm(baseUrl + copy.uri, copy.range, options.renderer);
		} else {
			throw new Error(`unknown encoding ${encoding}`);
		}
	}
	return { texture: sampledAsLightmap(tex), topFirst };
}

// RGBM (docs/CONVENTIONS.md, "Compact encodings"): rgb/255 × a/255 × range. The
// PNG's bytes are read as they are (no premultiplication, no colour conversion)
// and decoded texel by texel on the GPU (nearest sampling: the product is never
// taken of filtered values) into a float target, read back as a half-float
// texture that is then filtered as the light map. Rows keep the PNG's order.
async function decodeRgbm(url, range, renderer) {
	const blob = await (await fetch(url)).blob();
	const bitmap = await createImageBitmap(blob, {
		premultiplyAlpha: 'none',
		colorSpaceConversion: 'none',
		imageOrientation: 'none',
	});
	const { width, height } = bitmap;
	const src = new THREE.Texture(bitmap);
	src.flipY = false;
	src.premultiplyAlpha = false;
	src.colorSpace = THREE.NoColorSpace;
	src.minFilter = src.magFilter = THREE.NearestFilter;
	src.generateMipmaps = false;
	src.needsUpdate = true;
	const target = new THREE.WebGLRenderTarget(width, height, { type: THREE.FloatType, depthBuffer: false });
	const quad = new THREE.Mesh(
		new THREE.PlaneGeometry(2, 2),
		new THREE.ShaderMaterial({
			uniforms: { rgbm: { value: src }, range: { value: range } },
			vertexShader: 'varying vec2 vUv; void main() { vUv = uv; gl_Position = vec4(position.xy, 0.0, 1.0); }',
			fragmentShader:
				'uniform sampler2D rgbm; uniform float range; varying vec2 vUv;' +
				'void main() { vec4 p = texture2D(rgbm, vUv); gl_FragColor = vec4(p.rgb * p.a * range, 1.0); }',
		}),
	);
	const previous = renderer.getRenderTarget();
	renderer.setRenderTarget(target);
	renderer.render(quad, new THREE.OrthographicCamera(-1, 1, 1, -1, 0, 1));
	const texels = new Float32Array(width * height * 4);
	renderer.readRenderTargetPixels(target, 0, 0, width, height, texels);
	renderer.setRenderTarget(previous);
	src.dispose();
	target.dispose();
	quad.geometry.dispose();
	quad.material.dispose();
	bitmap.close();
	const half = new Uint16Array(texels.length);
	for (let i = 0; i < texels.length; i++) half[i] = THREE.DataUtils.toHalfFloat(texels[i]);
	return new THREE.DataTexture(half, width, height, THREE.RGBAFormat, THREE.HalfFloatType);
}

// The glTF's punctual lights as a Kiln bake left them: `applyKilnLights(gltf,
// options)` removes every light the bake holds (`baked`, the default) and keeps
// the `mixed` and `realtime` ones listed in the root's
// `extras.kiln_lightmaps.lights` ({name, node, mode}; docs/CONVENTIONS.md,
// "Mixed lighting") for three.js to draw in real time, with shadow maps: a
// mixed sun then adds its direct light, shadowed, to a light map that holds
// only its bounces. Directional lights get an orthographic shadow camera fitted
// to the scene's bounds (options.shadowMapSize, default 2048). Every mesh casts
// and receives shadows; the caller enables `renderer.shadowMap`. Returns the
// lights kept.
export function applyKilnLights(gltf, options = {}) {
	const listed = gltf.parser.json.extras?.kiln_lightmaps?.lights ?? [];
	const modes = new Map(listed.map((l) => [l.node, l.mode]));
	const node = (o) => gltf.parser.associations.get(o)?.nodes;
	const lights = [];
	gltf.scene.traverse((o) => o.isLight && lights.push(o));
	gltf.scene.updateMatrixWorld(true);
	const bounds = new THREE.Box3().setFromObject(gltf.scene);
	const sphere = bounds.getBoundingSphere(new THREE.Sphere());
	const size = options.shadowMapSize ?? 2048;
	let kept = 0;
	for (const l of lights) {
		// GLTFLoader makes a light-only node the light itself, else its child.
		const mode = modes.get(node(l) ?? node(l.parent)) ?? 'baked';
		if (mode === 'baked') {
			l.removeFromParent();
			continue;
		}
		kept++;
		if (!l.isDirectionalLight) continue;
		// The light's direction is target − position: move both back along it,
		// outside the scene, and fit the shadow camera's box to the scene's sphere.
		const from = l.getWorldPosition(new THREE.Vector3());
		const dir = l.target.getWorldPosition(new THREE.Vector3()).sub(from).normalize();
		const to = sphere.center.clone().addScaledVector(dir, -2 * sphere.radius);
		l.position.add(l.parent.worldToLocal(to.clone()).sub(l.parent.worldToLocal(from.clone())));
		l.castShadow = true;
		const cam = l.shadow.camera;
		[cam.left, cam.right, cam.bottom, cam.top] = [-1, 1, -1, 1].map((s) => s * sphere.radius);
		[cam.near, cam.far] = [sphere.radius, 3 * sphere.radius];
		cam.updateProjectionMatrix();
		l.shadow.mapSize.set(size, size);
		// Constant bias against acne, and a normal offset of one shadow-map texel.
		l.shadow.bias = -0.0005;
		l.shadow.normalBias = (2 * sphere.radius) / size;
	}
	gltf.scene.traverse((o) => {
		if (o.isMesh) o.castShadow = o.receiveShadow = true;
	});
	return kept;
}
