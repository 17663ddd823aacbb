// FluxView - draws a flux_frame_t the way the paper prints it: inverted grey (white = no
// trail, black = the frame's scale), with a legend bar that gives the scale. Pure: a frame
// in, an image out, no Swing, so it is tested headless (clients/java/SpyRenderTest.java).
package physarum.spy;

import java.awt.BasicStroke;
import java.awt.Color;
import java.awt.Font;
import java.awt.Graphics2D;
import java.awt.RenderingHints;
import java.awt.image.BufferedImage;
import physarum.flux_frame_t;

public final class FluxView {
    /** Pixels below the frame for the legend: bar, then one line of text. */
    public static final int LEGEND = 40;
    /** The legend bar: its top (below the frame), height and side margin, pixels. */
    public static final int BAR_TOP = 6, BAR_H = 12, BAR_MARGIN = 10;
    /** The narrowest image, so the legend's text always fits. */
    public static final int MIN_WIDTH = 260;

    /** The largest lattice side (README "Arena images"), hence frame side. */
    public static final int LATTICE_MAX = 4096;

    private FluxView() {}

    /** untrusted returns why f cannot be the daemon's (msgs/PROTOCOL.md "Trust": a frame's
     *  size is width * height, its sides on a lattice, downsample in [1, 64]), or null.
     *  Anyone on the group can publish: a 66-byte frame claiming 30000 x 30000 made the
     *  view allocate 3.4 GB. */
    public static String untrusted(flux_frame_t f) {
        if (f.width < 1 || f.height < 1 || f.width > LATTICE_MAX || f.height > LATTICE_MAX)
            return "a frame of " + f.width + " x " + f.height + " pixels";
        if (f.size != f.width * f.height || f.data == null || f.data.length != f.size)
            return "a frame whose size is not width x height";
        if (f.downsample < 1 || f.downsample > 64)
            return "a frame downsampled " + f.downsample + " times";
        return null;
    }

    /** zoomFor returns the largest whole zoom (>= 1) that fits the frame and its legend in
     *  w x h pixels. */
    public static int zoomFor(flux_frame_t f, int w, int h) {
        if (f.width <= 0 || f.height <= 0)
            return 1;
        int z = Math.min(w / f.width, (h - LEGEND) / f.height);
        return Math.max(1, z);
    }

    /** grey returns the paper's inverted grey for an 8-bit flux pixel (0..255). */
    public static int grey(int p) {
        return 255 - p;
    }

    /** render returns the frame at zoom pixels a frame pixel, row 0 (crop_y0) at the top,
     *  frame pixel (x, y) covering image pixels [x*zoom, (x+1)*zoom) and likewise in y, with
     *  the legend below. A frame whose size disagrees with its data is drawn as far as the
     *  data goes (the generated decoder has already checked size against data). */
    public static BufferedImage render(flux_frame_t f, int zoom) {
        int fw = Math.max(0, f.width) * zoom, fh = Math.max(0, f.height) * zoom;
        BufferedImage img = new BufferedImage(Math.max(fw, MIN_WIDTH), fh + LEGEND,
                                              BufferedImage.TYPE_INT_RGB);
        Graphics2D g = img.createGraphics();
        g.setColor(Color.WHITE);
        g.fillRect(0, 0, img.getWidth(), img.getHeight());
        drawPixels(img, f, zoom);
        drawLegend(g, f, fh, img.getWidth());
        g.dispose();
        return img;
    }

    private static void drawPixels(BufferedImage img, flux_frame_t f, int zoom) {
        int n = Math.min(f.data == null ? 0 : f.data.length, Math.max(0, f.width) * Math.max(0, f.height));
        for (int i = 0; i < n; i++) {
            int v = grey(f.data[i] & 0xff), rgb = v << 16 | v << 8 | v;
            int x0 = (i % f.width) * zoom, y0 = (i / f.width) * zoom;
            for (int y = y0; y < y0 + zoom; y++)
                for (int x = x0; x < x0 + zoom; x++)
                    img.setRGB(x, y, rgb);
        }
    }

    /** The bar runs white (0) to black (scale), left to right, as the pixels do. */
    private static void drawLegend(Graphics2D g, flux_frame_t f, int top, int width) {
        int y = top + BAR_TOP, x0 = BAR_MARGIN, x1 = width - BAR_MARGIN;
        for (int x = x0; x < x1; x++) {
            int v = grey((int)Math.round(255.0 * (x - x0) / Math.max(1, x1 - x0 - 1)));
            g.setColor(new Color(v, v, v));
            g.drawLine(x, y, x, y + BAR_H - 1);
        }
        g.setColor(Color.GRAY);
        g.setStroke(new BasicStroke(1));
        g.drawRect(x0 - 1, y - 1, x1 - x0 + 1, BAR_H + 1);
        g.setRenderingHint(RenderingHints.KEY_TEXT_ANTIALIASING, RenderingHints.VALUE_TEXT_ANTIALIAS_ON);
        g.setFont(new Font(Font.SANS_SERIF, Font.PLAIN, 11));
        g.setColor(Color.BLACK);
        int ty = y + BAR_H + 13;
        g.drawString("0", x0, ty);
        String hi = String.format("%.4g%s", f.scale, f.auto_scale ? " (auto)" : "");
        g.drawString(hi, x1 - g.getFontMetrics().stringWidth(hi), ty);
        String mid = (f.kind == 1 ? "occupancy" : "flux") + "  step " + f.step;
        g.drawString(mid, (x0 + x1 - g.getFontMetrics().stringWidth(mid)) / 2, ty);
    }
}
