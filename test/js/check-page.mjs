// A page in a real browser: playwright-core driving an installed Chromium (no download).
// Usage: node check-page.mjs URL [--table SELECTOR] [--count SELECTOR ...] [--screenshot FILE.png]
// Checks that the page loads (HTTP < 400), every <img> has loaded (lazy ones are scrolled
// into view first), no console error, page error or failed request happened (Chromium's
// own /favicon.ico request is ignored) and at least one element matches SELECTOR
// (default "table"). Each --count SELECTOR adds how many elements match it to "counts".
// Prints one JSON summary line; exit 1 on any problem, 2 on bad usage.
// The browser: $CHROMIUM_PATH, else /usr/bin/chromium or /usr/lib/chromium/chromium.
import { existsSync } from "node:fs";
import { chromium } from "playwright-core";

const args = process.argv.slice(2);
const option = (name, fallback) => {
  const at = args.indexOf(name);
  if (at < 0) return fallback;
  const value = args[at + 1];
  args.splice(at, 2);
  return value;
};
const tableSelector = option("--table", "table");
const countSelectors = [];
for (let selector = option("--count"); selector !== undefined; selector = option("--count")) {
  countSelectors.push(selector);
}
const screenshot = option("--screenshot", undefined);
const url = args[0];
if (!url) {
  console.error("usage: node check-page.mjs URL [--table SELECTOR] [--count SELECTOR ...] " +
                "[--screenshot FILE.png]");
  process.exit(2);
}
const executablePath = process.env.CHROMIUM_PATH
  ?? ["/usr/bin/chromium", "/usr/lib/chromium/chromium"].find(existsSync);
if (!executablePath) {
  console.error("no Chromium found (set CHROMIUM_PATH)");
  process.exit(2);
}
const browser = await chromium.launch({
  executablePath,
  headless: true,
  // --no-sandbox: as root (CI) Chromium's sandbox cannot start
  args: ["--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
         "--disable-background-networking", "--disable-extensions", "--no-first-run",
         "--mute-audio"],
  timeout: 60000,
});
const problems = [];
let summary;
try {
  const page = await browser.newPage({ viewport: { width: 1280, height: 900 } });
  const favicon = (where) => /\/favicon\.ico(\?|$)/.test(where ?? "");
  page.on("console", (message) => {
    if (message.type() === "error" && !favicon(message.location().url)) {
      problems.push(`console error: ${message.text()} (${message.location().url})`);
    }
  });
  page.on("pageerror", (error) => problems.push(`page error: ${error.message}`));
  page.on("requestfailed", (request) => {
    if (!favicon(request.url())) problems.push(`request failed: ${request.url()} ${request.failure()?.errorText}`);
  });
  page.on("response", (response) => {
    if (response.status() >= 400 && !favicon(response.url())) {
      problems.push(`HTTP ${response.status()}: ${response.url()}`);
    }
  });
  await page.goto(url, { waitUntil: "load", timeout: 60000 });
  await page.evaluate(async () => {
    for (const image of document.images) image.scrollIntoView();
    await Promise.all([...document.images].map((image) => (image.complete ? null : new Promise((done) => {
      image.addEventListener("load", done, { once: true });
      image.addEventListener("error", done, { once: true });
    }))));
    window.scrollTo(0, 0);
  });
  const images = await page.$$eval("img", (elements) => elements.map((e) => ({
    src: e.getAttribute("src"), complete: e.complete, width: e.naturalWidth, height: e.naturalHeight })));
  for (const image of images) {
    if (!image.complete || image.width === 0) problems.push(`image not loaded: ${image.src}`);
  }
  const tables = await page.locator(tableSelector).count();
  if (tables === 0) problems.push(`nothing matches ${tableSelector}`);
  const counts = {};
  for (const selector of countSelectors) counts[selector] = await page.locator(selector).count();
  summary = { url, browser: browser.version(), title: await page.title(), images,
              tables, counts, text: (await page.locator("body").innerText()).slice(0, 4000) };
  if (screenshot) await page.screenshot({ path: screenshot, fullPage: true });
} finally {
  await browser.close();
}
console.log(JSON.stringify({ ...summary, problems }));
for (const problem of problems) console.error(`FAIL ${problem}`);
process.exit(problems.length ? 1 : 0);
