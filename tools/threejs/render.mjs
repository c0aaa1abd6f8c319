// Render a Kiln bake with three.js in headless Chromium, to a PNG.
//
//   node tools/threejs/render.mjs --gltf DIR/<stem>.gltf --out shot.png
//        [--width W] [--height H] [--camera X,Y,Z] [--look X,Y,Z] [--fov DEG]
//        [--near N] [--far F] [--encoding exr|rgbm|ktx2] [--lambert] [--no-directional]
//        [--lights [--shadowmap N]]   (draw the lights the bake left to the runtime)
//        [--probe X,Y,Z,R [--albedo A]]   (a sphere lit by the bake's nearest light probe)
//
// Serves this directory and the bake's directory on 127.0.0.1 (an ephemeral
// port), drives Chromium (CHROMIUM, else /usr/bin/chromium) through
// puppeteer-core with SwiftShader's software WebGL, waits for index.html to
// draw its frame, and writes the canvas (alpha kept: 0 where nothing is drawn).

import http from 'node:http';
import fs from 'node:fs';
import path from 'node:path';
import { fileURLToPath } from 'node:url';
import puppeteer from 'puppeteer-core';

const here = path.dirname(fileURLToPath(import.meta.url));
const args = process.argv.slice(2);
const opt = {};
for (let i = 0; i < args.length; i++) {
	const k = args[i].replace(/^--/, '');
	if (k === 'lambert' || k === 'lights') opt[k] = '1';
	else if (k === 'no-directional') opt.directional = '0';
	else opt[k] = args[++i];
}
if (!opt.gltf || !opt.out) {
	console.error('usage: render.mjs --gltf DIR/<stem>.gltf --out shot.png [--width W] [--height H] [--camera X,Y,Z] [--look X,Y,Z] [--fov DEG] [--encoding exr|rgbm|ktx2] [--lambert] [--no-directional]');
	process.exit(2);
}
const bakeDir = path.dirname(path.resolve(opt.gltf));
const types = { '.html': 'text/html', '.js': 'text/javascript', '.mjs': 'text/javascript', '.json': 'application/json', '.gltf': 'model/gltf+json', '.png': 'image/png', '.wasm': 'application/wasm' };
const server = http.createServer((req, res) => {
	const u = decodeURIComponent(new URL(req.url, 'http://x').pathname);
	if (u === '/favicon.ico') {
		res.writeHead(204).end();
		return;
	}
	const [rootDir, rel] = u.startsWith('/bake/') ? [bakeDir, u.slice(6)] : [here, u.slice(1)];
	const file = path.resolve(rootDir, rel || 'index.html');
	if (!file.startsWith(rootDir + path.sep) || !fs.existsSync(file) || !fs.statSync(file).isFile()) {
		res.writeHead(404).end();
		return;
	}
	res.writeHead(200, { 'content-type': types[path.extname(file)] ?? 'application/octet-stream' });
	fs.createReadStream(file).pipe(res);
});
await new Promise((r) => server.listen(0, '127.0.0.1', r));
const port = server.address().port;
const q = new URLSearchParams({ gltf: `/bake/${path.basename(opt.gltf)}` });
for (const k of ['width', 'height', 'camera', 'look', 'fov', 'near', 'far', 'encoding', 'lambert', 'directional', 'lights', 'shadowmap', 'probe', 'albedo'])
	if (opt[k]) q.set(k, opt[k]);
const browser = await puppeteer.launch({
	executablePath: process.env.CHROMIUM ?? '/usr/bin/chromium',
	headless: true,
	args: ['--no-sandbox', '--use-angle=swiftshader', '--enable-unsafe-swiftshader', '--ignore-gpu-blocklist', '--disable-gpu-vsync', '--force-color-profile=srgb'],
});
let code = 0;
try {
	const page = await browser.newPage();
	const [w, h] = [Number(opt.width ?? 960), Number(opt.height ?? 720)];
	await page.setViewport({ width: w, height: h, deviceScaleFactor: 1 });
	page.on('console', (m) => m.type() === 'error' && console.error('page:', m.text()));
	await page.goto(`http://127.0.0.1:${port}/index.html?${q}`);
	await page.waitForFunction('window.kilnReady || window.kilnError', { timeout: 120000 });
	const err = await page.evaluate('window.kilnError');
	if (err) throw new Error(err);
	const canvas = await page.$('canvas');
	await canvas.screenshot({ path: opt.out, omitBackground: true });
	console.log(`rendered ${opt.gltf} (${await page.evaluate('window.kilnLit')} lightmapped meshes, ${opt.encoding ?? 'exr'}) → ${opt.out}`);
} catch (e) {
	console.error(`render.mjs: ${e.message ?? e}`);
	code = 1;
} finally {
	await browser.close();
	server.close();
}
process.exit(code);
