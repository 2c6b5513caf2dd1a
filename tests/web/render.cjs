// Render a .glb's first camera with three.js (GLTFLoader) in headless Chromium driven
// by playwright-core; write the canvas as a PNG.
//   node tests/web/render.cjs model.glb out.png size chromium-path [lightmap]
// Without "lightmap" the page has no material code at all (the unlit form); with it,
// the few lines docs/gltf.md gives put each material's MOZ_lightmap on its lightMap.
// Files are served to the page from memory (page.route): the page, three.js from
// node_modules and the model; nothing listens on a socket.
const fs = require("fs");
const path = require("path");
const { chromium } = require("playwright-core");

const [glb, out, sizeText, executable, mode] = process.argv.slice(2);
const size = parseInt(sizeText, 10);
const threeRoot = (process.env.NODE_PATH || "").split(path.delimiter)
  .map((p) => path.join(p, "three")).find((p) => fs.existsSync(path.join(p, "package.json")));
const page_html = `<!doctype html><html><body style="margin:0">
<script type="importmap">{"imports": {"three": "/three/build/three.module.js",
  "three/addons/": "/three/examples/jsm/"}}</script>
<script type="module">
import * as THREE from "three";
import { GLTFLoader } from "three/addons/loaders/GLTFLoader.js";
const size = ${size};
const renderer = new THREE.WebGLRenderer({ antialias: false, preserveDrawingBuffer: true });
renderer.setPixelRatio(1);
renderer.setSize(size, size);
renderer.setClearColor(0x000000, 1);
document.body.appendChild(renderer.domElement);
const lightmaps = ${mode === "lightmap"};
new GLTFLoader().load("/model.glb", async (gltf) => {
  if (lightmaps) {           // MOZ_lightmap -> three.js lightMap (docs/gltf.md)
    const jobs = [];
    gltf.scene.traverse((o) => {
      const ext = o.isMesh && o.material.userData.gltfExtensions?.MOZ_lightmap;
      if (!ext) return;
      jobs.push(gltf.parser.getDependency("texture", ext.index).then((texture) => {
        texture.channel = ext.texCoord;             // TEXCOORD_1 is three.js's uv1
        texture.colorSpace = THREE.SRGBColorSpace;
        o.material.lightMap = texture;
        o.material.lightMapIntensity = ext.intensity;
        o.material.needsUpdate = true;
      }));
    });
    await Promise.all(jobs);
  }
  const camera = gltf.cameras[0];
  camera.aspect = 1;
  camera.updateProjectionMatrix();
  gltf.scene.updateMatrixWorld(true);
  renderer.render(gltf.scene, camera);
  window.result = { png: renderer.domElement.toDataURL("image/png"),
                    revision: THREE.REVISION, outputColorSpace: renderer.outputColorSpace,
                    toneMapping: renderer.toneMapping };
}, undefined, (error) => { window.result = { error: String(error) }; });
</script></body></html>`;

const types = { ".js": "text/javascript", ".glb": "model/gltf-binary", ".html": "text/html" };

(async () => {
  const browser = await chromium.launch({
    executablePath: executable, headless: true,
    args: ["--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--no-sandbox",
           "--disable-gpu-sandbox"],
  });
  try {
    const page = await browser.newPage({ viewport: { width: size, height: size } });
    const messages = [];
    page.on("console", (m) => messages.push(m.text()));
    page.on("pageerror", (e) => messages.push(String(e)));
    await page.route("http://model.test/**", async (route) => {
      const url = new URL(route.request().url());
      let file = null, body = null;
      if (url.pathname === "/index.html") body = page_html;
      else if (url.pathname === "/model.glb") file = glb;
      else if (url.pathname.startsWith("/three/"))
        file = path.join(threeRoot, url.pathname.slice("/three/".length));
      if (body === null && (file === null || !fs.existsSync(file)))
        return route.fulfill({ status: 404, body: "" });
      await route.fulfill({ status: 200, body: body !== null ? body : fs.readFileSync(file),
                            contentType: types[path.extname(url.pathname)] || "application/octet-stream" });
    });
    await page.goto("http://model.test/index.html");
    await page.waitForFunction(() => window.result !== undefined, null, { timeout: 60000 });
    const result = await page.evaluate(() => window.result);
    if (result.error) throw new Error(result.error + "\n" + messages.join("\n"));
    fs.writeFileSync(out, Buffer.from(result.png.split(",")[1], "base64"));
    delete result.png;
    process.stdout.write(JSON.stringify({ ...result, messages }));
  } finally {
    await browser.close();
  }
})().catch((error) => { process.stderr.write(String(error.stack || error) + "\n"); process.exit(2); });
