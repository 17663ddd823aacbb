// BlobsView - draws a blobs_t: each blob's bounding box, its centroid as a filled disc and
// its id, in a colour of its own, over the arena's extent. Pure, like FluxView, so it is
// tested headless.
package physarum.spy;

import java.awt.BasicStroke;
import java.awt.Color;
import java.awt.Font;
import java.awt.Graphics2D;
import java.awt.RenderingHints;
import java.awt.image.BufferedImage;
import physarum.blob_t;
import physarum.blobs_t;

public final class BlobsView {
    /** Pixels below the drawing for the caption. */
    public static final int CAPTION = 20;

    private static final Color[] PALETTE = {
        new Color(0xd62728), new Color(0x1f77b4), new Color(0x2ca02c), new Color(0x9467bd),
        new Color(0xff7f0e), new Color(0x8c564b), new Color(0xe377c2), new Color(0x17becf)};

    private BlobsView() {}

    /** colour returns blob id's colour: fixed per id, so a blob keeps it from frame to frame. */
    public static Color colour(int id) {
        return PALETTE[Math.floorMod(id, PALETTE.length)];
    }

    /** untrusted returns why b cannot be the daemon's (msgs/PROTOCOL.md "Trust": boxes and
     *  centroids on a lattice of at most FluxView.LATTICE_MAX), or null: the view's size
     *  follows the farthest box, and a forged one 30000 cells out cost 3.6 GB. */
    public static String untrusted(blobs_t b) {
        if (b.nblobs < 0 || b.blobs == null || b.blobs.length != b.nblobs)
            return "a blob count that is not its list's";
        for (blob_t bl : b.blobs) {
            boolean box = 0 <= bl.x0 && bl.x0 <= bl.x1 && bl.x1 < FluxView.LATTICE_MAX
                          && 0 <= bl.y0 && bl.y0 <= bl.y1 && bl.y1 < FluxView.LATTICE_MAX;
            boolean centre = bl.cx >= 0 && bl.cx < FluxView.LATTICE_MAX && bl.cy >= 0
                             && bl.cy < FluxView.LATTICE_MAX; // false for NaN too
            if (!box || !centre)
                return "blob " + bl.id + " off any lattice";
        }
        return null;
    }

    /** extent returns the side, cells, of the square drawn: blobs_t does not carry the
     *  lattice size, so the farthest bounding box, rounded up to 50 cells (at least 50). */
    public static int extent(blobs_t b) {
        int m = 1;
        for (int i = 0; i < b.nblobs; i++)
            m = Math.max(m, Math.max(b.blobs[i].x1, b.blobs[i].y1) + 1);
        return (m + 49) / 50 * 50;
    }

    /** px returns the image pixel of lattice coordinate c (cells) at zoom: cell i covers
     *  [i*zoom, (i+1)*zoom). */
    public static int px(double c, int zoom) {
        return (int)Math.floor(c * zoom);
    }

    /** render returns the blobs on a white square of side cells*zoom, with a caption of
     *  step, particle and blob counts below. */
    public static BufferedImage render(blobs_t b, int cells, int zoom) {
        int side = Math.max(1, cells) * zoom;
        BufferedImage img = new BufferedImage(Math.max(side, 200), side + CAPTION,
                                              BufferedImage.TYPE_INT_RGB);
        Graphics2D g = img.createGraphics();
        g.setColor(Color.WHITE);
        g.fillRect(0, 0, img.getWidth(), img.getHeight());
        g.setColor(Color.LIGHT_GRAY);
        g.drawRect(0, 0, side - 1, side - 1);
        g.setRenderingHint(RenderingHints.KEY_TEXT_ANTIALIASING, RenderingHints.VALUE_TEXT_ANTIALIAS_ON);
        g.setFont(new Font(Font.SANS_SERIF, Font.BOLD, 11));
        for (int i = 0; i < b.nblobs; i++)
            drawBlob(g, b.blobs[i], zoom);
        g.setFont(new Font(Font.SANS_SERIF, Font.PLAIN, 11));
        g.setColor(Color.BLACK);
        g.drawString(String.format("step %d  %d blobs  %d particles, %d strays", b.step, b.nblobs,
                                   b.particles, b.strays), 4, side + 14);
        g.dispose();
        return img;
    }

    /** The disc's radius grows with the zoom so it stays visible, but never under 2 px. */
    private static void drawBlob(Graphics2D g, blob_t bl, int zoom) {
        Color c = colour(bl.id);
        g.setColor(c);
        g.setStroke(new BasicStroke(Math.max(1, zoom / 2)));
        g.drawRect(bl.x0 * zoom, bl.y0 * zoom, (bl.x1 - bl.x0 + 1) * zoom - 1,
                   (bl.y1 - bl.y0 + 1) * zoom - 1);
        int x = px(bl.cx, zoom), y = px(bl.cy, zoom), r = Math.max(2, zoom);
        g.fillOval(x - r, y - r, 2 * r + 1, 2 * r + 1);
        g.drawString(Integer.toString(bl.id), x + r + 2, y - r - 1);
    }
}
