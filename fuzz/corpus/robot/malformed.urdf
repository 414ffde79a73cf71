<robot name="x"><link name="base"><link name="tool"/></robot>
