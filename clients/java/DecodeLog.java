// DecodeLog - a headless check of the lcm-spy types: reads an lcm-logger file and decodes
// every physarumd message with the generated Java classes, exactly as lcm-spy would.
//
// Usage: java -cp lcm.jar:physarum_types.jar:. DecodeLog LOGFILE PREFIX
// Prints one JSON object of counts per channel; exits 1 if a message fails to decode or
// the log holds none.
import java.io.IOException;
import java.util.Map;
import java.util.TreeMap;
import lcm.logging.Log;

public class DecodeLog {
    static Object decode(String suffix, byte[] data) throws IOException {
        switch (suffix) {
        case "FLUX": return new physarum.flux_frame_t(data);
        case "BLOBS": return new physarum.blobs_t(data);
        case "STIMULI": return new physarum.stimuli_t(data);
        case "STATUS": return new physarum.status_t(data);
        case "EVENTS": return new physarum.event_t(data);
        default: return null;
        }
    }

    public static void main(String[] args) throws IOException {
        if (args.length != 2) {
            System.err.println("usage: DecodeLog LOGFILE PREFIX");
            System.exit(2);
        }
        Log log = new Log(args[0], "r");
        Map<String, Integer> counts = new TreeMap<>();
        int failures = 0;
        long lastStep = -1;
        while (true) {
            Log.Event ev;
            try {
                ev = log.readNext();
            } catch (java.io.EOFException end) {
                break;
            }
            if (!ev.channel.startsWith(args[1]))
                continue;
            String suffix = ev.channel.substring(args[1].length());
            try {
                Object m = decode(suffix, ev.data);
                if (m == null)
                    continue;
                if (m instanceof physarum.status_t)
                    lastStep = ((physarum.status_t) m).step;
                counts.merge(suffix, 1, Integer::sum);
            } catch (IOException bad) {
                failures++;
                System.err.println("cannot decode " + ev.channel + ": " + bad);
            }
        }
        StringBuilder out = new StringBuilder("{");
        for (Map.Entry<String, Integer> e : counts.entrySet())
            out.append(out.length() > 1 ? "," : "").append('"').append(e.getKey()).append("\":").append(e.getValue());
        out.append(out.length() > 1 ? "," : "").append("\"failures\":").append(failures)
           .append(",\"last_status_step\":").append(lastStep).append('}');
        System.out.println(out);
        System.exit(failures == 0 && !counts.isEmpty() ? 0 : 1);
    }
}
