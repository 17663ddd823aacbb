// Launch - physarum-spy's entry point: lcm-spy's main, after checking there is a display to
// open, so that a missing one costs one line rather than a Java stack trace.
package physarum.spy;

import java.awt.GraphicsEnvironment;

public final class Launch {
    private Launch() {}

    /** noDisplay returns why no window can open, or null if one can. */
    static String noDisplay() {
        String d = System.getenv("DISPLAY");
        if (d == null || d.isEmpty())
            return "no display (set DISPLAY, or run under xvfb-run)";
        try {
            if (GraphicsEnvironment.isHeadless())
                return "Java runs headless here (install openjdk-17-jre, not only -headless)";
            GraphicsEnvironment.getLocalGraphicsEnvironment().getScreenDevices();
        } catch (Throwable e) { // AWTError, UnsatisfiedLinkError: the toolkit cannot start
            return "cannot open display " + d + " (" + e.getMessage()
                + "); set DISPLAY, or run under xvfb-run";
        }
        return null;
    }

    public static void main(String[] args) throws Exception {
        boolean help = false;
        for (String a : args)
            help |= a.equals("-h") || a.equals("--help");
        String why = help ? null : noDisplay();
        if (why != null) {
            System.err.println("physarum-spy: " + why);
            System.exit(1);
        }
        lcm.spy.Spy.main(args);
    }
}
